# Fig. 5 (heuristic quality: superior vs inferior heuristic, and each heuristic alone). Tasks
# are our choice (the text does not name the figure's).
tasks: [FetchPush-v4, PandaPush-v3]
methods: [sherpa, heuristic]
variants: [superior, inferior]
seeds: [0, 1, 2, 3, 4]
