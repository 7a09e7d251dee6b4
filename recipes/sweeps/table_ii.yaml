# Table II (segments and phase rewards), on the short- and the four long-horizon tasks.
tasks: [FetchReach-v4, FetchPush-v4, FetchPickAndPlace-v4, FetchSlide-v4, PandaPush-v3, PandaPickAndPlace-v3, FetchStack-v0, PandaStack-v3, FetchClean-v0, FetchBoxPlace-v0]
methods: [herpa, sherpa, herpa+pr, sherpa+pr, heuristic]
seeds: [0, 1, 2, 3, 4]
