"""Imitation-learning losses of the paper's Table I baselines, as TorchRL :class:`LossModule` s.

Every loss reads one batch of rows in which the demonstration (expert) rows are those with
``relay_source == HEURISTIC`` (:class:`~torchrl_sherpa.demos.DemoReplay` tags them so) and
the others are online or union rows. ``r_env`` is never read: an IL method learns from the
demonstrations alone (plus, for the online ones, its own interaction).

==================== ============================================================== =========
loss                 objective (expert rows E, other rows P, γ the discount)        data
==================== ============================================================== =========
:class:`BCLoss`       ``E_E ||μ(s) - a||²`` (TorchRL's ``BCLoss``, the mode μ)       offline
:class:`AdversarialIRLLoss` ``gail``: D(s,a) by TorchRL's ``GAILLoss`` (BCE + GP),   online
                     SAC on ``r = -log(1 - D)``; ``airl``: logit ``f - log π``,
                     ``f = g(s,a) + γ h(s') - h(s)``, SAC on ``r = f``
:class:`IQLearnLoss`  inverse soft-Q, χ²: ``-E_E[Q - γV'] + E_{E∪P}[V - γV']``        online
                     ``+ E_{E∪P}[(Q - γV')²] / (4 α_χ²)``; SAC's actor on Q
:class:`ValueDICELoss` ``min_ν max_π log E_mix[e^{ν - γν'}] - (1-α)(1-γ)E_E[ν(s, π)]``  online
                     ``- α E_P[ν - γν']`` (replay-regularised, α = mixing)
:class:`DemoDICELoss` D(s,a) expert vs union, ``R = logit``; ν(s) by                 offline
                     ``(1-γ)E[ν(s_0)] + (1+α) log E_U[e^{(R + γν' - ν)/(1+α)}]``;
                     π by ``E_U[w log π(a|s)]``, ``w ∝ e^{(R + γν' - ν)/(1+α)}``
==================== ============================================================== =========

Their sources and choices (network sizes, coefficients) are in ``docs/methods.md``.

Modules: :mod:`~torchrl_sherpa.imitation.common` (mask, networks, penalty),
:mod:`~torchrl_sherpa.imitation.losses` (BC, GAIL/AIRL, IQ-Learn),
:mod:`~torchrl_sherpa.imitation.dice` (ValueDICE, DemoDICE).
"""

from torchrl_sherpa.imitation.common import SOURCE_KEY, StateActionNet, StateNet, expert_mask, gradient_penalty
from torchrl_sherpa.imitation.dice import DemoDICELoss, ValueDICELoss
from torchrl_sherpa.imitation.losses import AdversarialIRLLoss, BCLoss, IQLearnLoss

__all__ = [
    "AdversarialIRLLoss", "BCLoss", "DemoDICELoss", "IQLearnLoss", "StateActionNet", "StateNet", "ValueDICELoss",
    "SOURCE_KEY", "expert_mask", "gradient_penalty",
]
