# @package _global_
# Behaviour cloning (Table I, IL): l2 between the actor's mode and the demonstrated action, on
# demos.episodes successful heuristic episodes (demos.path, or collected into the run directory).
# Offline: the env is stepped with the actor only to keep the env-step axis; nothing is stored.
method: bc
