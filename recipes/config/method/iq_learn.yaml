# @package _global_
# IQ-Learn (Table I, IL), online, chi^2-regularised inverse soft-Q (il.chi2_alpha); SAC's actor on
# the learned Q with a fixed temperature il.iq_temperature; demos + online rows.
method: iq_learn
