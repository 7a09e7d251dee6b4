# Table I (short-horizon tasks, five seeds): the IL baselines (500 heuristic demonstrations each,
# collected into each run's directory unless demos.path= is given), the RL and RL+Heu methods,
# and the heuristic.
tasks: [FetchReach-v4, FetchPush-v4, FetchPickAndPlace-v4, FetchSlide-v4, PandaPush-v3, PandaPickAndPlace-v3]
methods: [bc, gail, airl, iq_learn, valuedice, demodice, sac_her, td3_her, rlingua, sherpa, heuristic]
seeds: [0, 1, 2, 3, 4]
