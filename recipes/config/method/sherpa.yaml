# @package _global_
# SHERPA (paper §III-B): the relay hands each episode's segments to the actor or the heuristic
# (relay.num_segments, default 2); D_H / D_RL, B/2 from each; plain SAC; hard target copy every
# optim.hard_update_interval=128 gradient steps (optim.target_update=auto). +PR: phase_reward=true.
method: sherpa
