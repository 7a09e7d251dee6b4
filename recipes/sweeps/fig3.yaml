# Fig. 3 (long-horizon learning curves). Of the paper's four long-horizon tasks only PandaStack
# exists here (FetchStack / FetchClean / FetchBoxPlace are not built yet).
tasks: [PandaStack-v3]
methods: [sac_her, rlingua, sherpa, sherpa+pr, heuristic]
seeds: [0, 1, 2, 3, 4]
