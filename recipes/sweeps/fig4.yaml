# Fig. 4 (number of segments; sherpa is n = 2). The paper's figure does not name its tasks in
# the text; these two are our choice, one short- and one long-horizon.
tasks: [FetchPush-v4, PandaStack-v3]
methods: [sherpa-seg1, sherpa, sherpa-seg3, sherpa-seg5, sherpa-seg10]
seeds: [0, 1, 2, 3, 4]
