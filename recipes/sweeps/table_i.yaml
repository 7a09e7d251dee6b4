# Table I (short-horizon tasks, five seeds). The IL baselines of the paper are not part of
# this project.
tasks: [FetchReach-v4, FetchPush-v4, FetchPickAndPlace-v4, FetchSlide-v4, PandaPush-v3, PandaPickAndPlace-v3]
methods: [sac_her, td3_her, rlingua, sherpa, heuristic]
seeds: [0, 1, 2, 3, 4]
