"""Which heuristic (and which settings) each task and variant gets."""

from __future__ import annotations

from typing import Callable

from torchrl_sherpa.heuristics.base import Heuristic
from torchrl_sherpa.heuristics.strategies import (
    PickAndPlaceHeuristic,
    PushHeuristic,
    ReachHeuristic,
    SlideHeuristic,
    StackHeuristic,
)

__all__ = ["HEURISTICS", "VARIANTS", "make_heuristic"]

VARIANTS = ("superior", "inferior")

#: task -> variant -> factory. Inferior variants degrade the way the paper did (§IV-C-3).
HEURISTICS: dict[str, dict[str, Callable[[], Heuristic]]] = {
    "FetchReach-v4": {
        "superior": lambda: ReachHeuristic(action_dim=4),
        # lower move velocity
        "inferior": lambda: ReachHeuristic(action_dim=4, max_speed=0.058),
    },
    "FetchPush-v4": {
        "superior": lambda: PushHeuristic(action_dim=4),
        # relaxed rule-satisfaction thresholds
        "inferior": lambda: PushHeuristic(action_dim=4, align_tol=0.04, height_tol=0.04),
    },
    "FetchPickAndPlace-v4": {
        "superior": lambda: PickAndPlaceHeuristic(),
        # lower move velocity
        "inferior": lambda: PickAndPlaceHeuristic(max_speed=0.25),
    },
    "FetchSlide-v4": {
        "superior": lambda: SlideHeuristic(),
        # no contact-angle correction
        "inferior": lambda: SlideHeuristic(angle_correction=False),
    },
    "PandaReach-v3": {
        "superior": lambda: ReachHeuristic(action_dim=3),
        "inferior": lambda: ReachHeuristic(action_dim=3, max_speed=0.1),
    },
    "PandaPush-v3": {
        "superior": lambda: PushHeuristic(action_dim=3, obj_slice=(6, 9), push_speed=0.3),
        "inferior": lambda: PushHeuristic(action_dim=3, obj_slice=(6, 9), align_tol=0.04, height_tol=0.04),
    },
    "PandaPickAndPlace-v3": {
        "superior": lambda: PickAndPlaceHeuristic(obj_slice=(7, 10), width_slice=(6, 7), block=0.04),
        "inferior": lambda: PickAndPlaceHeuristic(obj_slice=(7, 10), width_slice=(6, 7), block=0.04, max_speed=0.25),
    },
    "PandaStack-v3": {
        "superior": lambda: StackHeuristic(),
        "inferior": lambda: StackHeuristic(max_speed=0.3),
    },
}


def make_heuristic(task: str, variant: str = "superior") -> Heuristic:
    """Builds the heuristic of ``task`` (``variant``: ``"superior"`` or ``"inferior"``).

    Raises:
        ValueError: for an unknown task or variant, naming what exists.

    Examples:
        >>> make_heuristic("FetchReach-v4", "inferior").max_speed
        0.058
    """
    if task not in HEURISTICS:
        raise ValueError(
            f"No heuristic for task {task!r}. Tasks with heuristics: {', '.join(sorted(HEURISTICS))}."
        )
    if variant not in HEURISTICS[task]:
        raise ValueError(
            f"Unknown heuristic variant {variant!r} for {task}. Variants: {', '.join(HEURISTICS[task])}."
        )
    return HEURISTICS[task][variant]()
