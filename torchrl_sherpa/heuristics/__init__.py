"""Heuristic policies π_H and their registry.

Examples:
    >>> from torchrl_sherpa.heuristics import make_heuristic
    >>> h = make_heuristic("FetchPush-v4")
    >>> h.condition_names
    ('above_prepush_point', 'aligned_behind_block', 'block_at_goal')
"""

from torchrl_sherpa.heuristics import coords
from torchrl_sherpa.heuristics.base import Heuristic, RuleHeuristic, exclusive, move_towards
from torchrl_sherpa.heuristics.long_horizon import FetchBoxPlaceHeuristic, FetchCleanHeuristic, FetchStackHeuristic
from torchrl_sherpa.heuristics.loading import (
    HeuristicValidationError,
    build_heuristic,
    load_heuristic,
    validate_heuristic,
)
from torchrl_sherpa.heuristics.registry import HEURISTICS, VARIANTS, make_heuristic
from torchrl_sherpa.heuristics.strategies import (
    PickAndPlaceHeuristic,
    PushHeuristic,
    ReachHeuristic,
    SlideHeuristic,
    StackHeuristic,
)

__all__ = [
    "HEURISTICS",
    "VARIANTS",
    "FetchBoxPlaceHeuristic",
    "FetchCleanHeuristic",
    "FetchStackHeuristic",
    "Heuristic",
    "HeuristicValidationError",
    "PickAndPlaceHeuristic",
    "PushHeuristic",
    "ReachHeuristic",
    "RuleHeuristic",
    "SlideHeuristic",
    "StackHeuristic",
    "build_heuristic",
    "coords",
    "exclusive",
    "load_heuristic",
    "validate_heuristic",
    "make_heuristic",
    "move_towards",
]
