# @package _global_
# Lever 6, Q-filtered imitation of the heuristic's rows (a departure from the paper, whose SHERPA
# has no behaviour cloning): RLingua's term, weight 1 (its default here), over D_H's rows, kept
# only where the critics value the heuristic's action at least as the actor's (Nair et al., 2018).
preset: qbc
bc:
  weight: 1.0
  q_filter: true
