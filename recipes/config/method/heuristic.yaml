# @package _global_
# The heuristic alone: no learning; evaluated like an actor, with the same summary.json.
method: heuristic
