# @package _global_
# ValueDICE (Table I, IL): min over nu, max over the actor of the Donsker-Varadhan objective, with
# replay regularisation il.valuedice_alpha; nu's learning rate il.lr (its default 1e-3), the actor's
# il.actor_lr (its default 1e-4): nu must outpace the actor.
method: valuedice
