# @package _global_
# Lever 6b, unfiltered imitation of the heuristic's rows (a departure from the paper, whose SHERPA
# has no behaviour cloning): RLingua's term, weight 1, over every D_H row of the batch. Tried after
# +preset=qbc, whose Q-filter kept only 10-21% of the heuristic rows on PandaPush-v3 (50.4% at
# 20,000 env steps, level with sherpa), while BC alone on 500 heuristic demos reached 92.3% there
# at 10,000 (docs/results/il/): the pull towards the heuristic is what the filter took away.
preset: imitate
bc:
  weight: 1.0
  q_filter: false
