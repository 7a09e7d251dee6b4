# @package _global_
# Levers 2a + 5 combined (a departure from the paper): RLPD's critic LayerNorm (+preset=layernorm,
# the best row at 50k env steps, docs/results/fast/) with one gradient step per two env steps
# (+preset=half_utd, which lost nothing per env step at 20k on PandaPush-v3 with 0.61x the CPU
# minutes, docs/results/cheap/). Measured at the issue's budgets (docs/results/fast_half/, 2 seeds):
# PandaPush-v3 50k 90.6 / 91.8% vs the heuristic's 94.0% on the same episodes, FetchPush-v4 40k
# 68.4 / 73.8% vs 100%: level with +preset=fast at half its updates.
preset: layernorm_half_utd
network:
  critic_layer_norm: true
optim:
  utd_ratio: 0.5
