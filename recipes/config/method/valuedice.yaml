# @package _global_
# ValueDICE (Table I, IL): min over nu, max over the actor of the Donsker-Varadhan objective, with
# replay regularisation il.valuedice_alpha; nu's learning rate il.lr, the actor's optim.lr.
method: valuedice
