# @package _global_
# AIRL (Table I, IL): discriminator logit f(s,a,s') - log pi(a|s), f = g(s,a) + gamma h(s') - h(s);
# SAC trained on r = f (its entropy term is the -log pi part). il.hidden, il.lr, il.gp_lambda, il.gp_target;
# il.airl_logp_clip=10 clamps the -log pi term (FetchPush: 22% vs 6% at 10k steps, docs/results/il).
method: airl
