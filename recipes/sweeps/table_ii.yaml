# Table II (segments and phase rewards), on the short-horizon tasks and the long-horizon task we have.
tasks: [FetchReach-v4, FetchPush-v4, FetchPickAndPlace-v4, FetchSlide-v4, PandaPush-v3, PandaPickAndPlace-v3, PandaStack-v3]
methods: [herpa, sherpa, herpa+pr, sherpa+pr, heuristic]
seeds: [0, 1, 2, 3, 4]
