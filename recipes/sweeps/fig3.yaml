# Fig. 3 (long-horizon learning curves) on the paper's four long-horizon tasks (FetchStack,
# FetchClean, FetchBoxPlace are ours: docs/tasks.md).
tasks: [FetchStack-v0, PandaStack-v3, FetchClean-v0, FetchBoxPlace-v0]
methods: [sac_her, rlingua, sherpa, sherpa+pr, heuristic]
seeds: [0, 1, 2, 3, 4]
