"""Which heuristic (and which settings) each task and variant gets."""

from __future__ import annotations

from typing import Callable

from torchrl_sherpa.heuristics.base import Heuristic
from torchrl_sherpa.heuristics.long_horizon import (
    FetchBoxPlaceHeuristic,
    FetchCleanHeuristic,
    FetchStackHeuristic,
)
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
        # strike toward the goal (contact-angle correction) at a speed growing with the root of
        # the distance (a free puck slides v0²/2a); a puck farther than 0.4 m from its goal is
        # carried at a speed linear in that distance until 0.4 m from it, then let go
        # (docs/heuristics.md)
        "superior": lambda: SlideHeuristic(angle_correction=True, strike_reach=0.45, follow_through=True,
                                           release_dist=0.4, carry_reach=0.6),
        # weaker strike, no carry (the paper removed a contact-angle correction: docs/heuristics.md)
        "inferior": lambda: SlideHeuristic(angle_correction=False, strike_gain=1.6),
    },
    "PandaReach-v3": {
        "superior": lambda: ReachHeuristic(action_dim=3),
        "inferior": lambda: ReachHeuristic(action_dim=3, max_speed=0.06),
    },
    "PandaPush-v3": {
        # on PyBullet the loose thresholds re-approach less often: 94.8% vs 84.2% (500 episodes)
        "superior": lambda: PushHeuristic(action_dim=3, obj_slice=(6, 9), align_tol=0.04, height_tol=0.04),
        # over-strict rule-satisfaction thresholds (the analogue of FetchPush's degradation)
        "inferior": lambda: PushHeuristic(action_dim=3, obj_slice=(6, 9), push_speed=0.3),
    },
    "PandaPickAndPlace-v3": {
        # a 2 cm grasp test (Fetch's 1.2 cm): with 1.2 cm the first fast carry step shifts the
        # block in the fingers past the test, the gripper opens and flings it out of reach
        # (83.2% -> 100.0% on docs' 500 episodes; docs/heuristics.md)
        "superior": lambda: PickAndPlaceHeuristic(obj_slice=(7, 10), width_slice=(6, 7), block=0.04, grasp_tol=0.02),
        # lower move velocity
        "inferior": lambda: PickAndPlaceHeuristic(obj_slice=(7, 10), width_slice=(6, 7), block=0.04, grasp_tol=0.02,
                                                  max_speed=0.2),
    },
    "PandaStack-v3": {
        # full speed knocks the lower block off (52.6% at 1.0 vs 80% at 0.5, 100 episodes)
        "superior": lambda: StackHeuristic(max_speed=0.5),
        # lower move velocity
        "inferior": lambda: StackHeuristic(max_speed=0.15),
    },
    # ours (docs/tasks.md); the inferior variants lower the move velocity so the episode's time
    # runs out (caps chosen on 20-30-episode probes: success falls steeply with the cap)
    "FetchStack-v0": {
        "superior": lambda: FetchStackHeuristic(),
        "inferior": lambda: FetchStackHeuristic(max_speed=0.32),
    },
    "FetchClean-v0": {
        "superior": lambda: FetchCleanHeuristic(),
        "inferior": lambda: FetchCleanHeuristic(max_speed=0.55),
    },
    "FetchBoxPlace-v0": {
        "superior": lambda: FetchBoxPlaceHeuristic(),
        "inferior": lambda: FetchBoxPlaceHeuristic(max_speed=0.45),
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
