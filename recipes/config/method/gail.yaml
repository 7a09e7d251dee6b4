# @package _global_
# GAIL (Table I, IL), off-policy: TorchRL's GAILLoss discriminator (BCE + gradient penalty
# il.gp_lambda) on demo vs online rows; SAC trained on r = -log(1 - D) (no env reward).
method: gail
