"""Task cards: what a heuristic's author (a person or an LLM) needs to know about each task.

A card says what the observation holds and where (the indices the built-in heuristics read),
what an action does, the success rule, the episode length, and the
:class:`~torchrl_sherpa.heuristics.Heuristic` API the answer must implement. :func:`task_card`
renders one as text; :func:`build_prompt` turns it, with a built-in heuristic of another task
as an example, into the prompt of ``recipes/generate_heuristic.py`` (``--print-prompt`` prints
it, so the same prompt can be used by hand).

Examples:
    >>> "observation[..., 3:6]" in task_card("FetchPush-v4")
    True
    >>> example_task("FetchPush-v4")
    'FetchPickAndPlace-v4'
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass

from torchrl_sherpa.envs import task_spec

__all__ = ["CARDS", "Card", "build_prompt", "example_task", "task_card"]

_FETCH_ACTION = ("4 numbers in [-1, 1]: [0:3] move the gripper by up to 5 cm per step along x, y, z "
                 "(1 unit = 5 cm of target motion); [3] opens (+1) or closes (-1) the fingers")
_PANDA_ACTION3 = "3 numbers in [-1, 1]: move the end effector by up to 5 cm per step along x, y, z (fingers stay closed)"
_PANDA_ACTION4 = ("4 numbers in [-1, 1]: [0:3] move the end effector by up to 5 cm per step along x, y, z; "
                  "[3] opens (+1) or closes (-1) the fingers")
_FETCH_OBJ = {
    "observation[..., 0:3]": "gripper position (m)", "observation[..., 3:6]": "block position",
    "observation[..., 6:9]": "block position minus gripper position",
    "observation[..., 9:11]": "the two finger joints (their sum is the opening, ~0.1 open, ~0.05 on a block)",
    "observation[..., 11:14]": "block rotation (Euler)", "observation[..., 14:17]": "block velocity rel. gripper x dt",
    "observation[..., 20:23]": "gripper velocity x dt",
}
_PANDA_OBJ = {
    "observation[..., 0:3]": "end-effector position (m)", "observation[..., 3:6]": "end-effector velocity",
    "observation[..., 6:7]": "finger opening (m; ~0.08 open)", "observation[..., 7:10]": "block position",
    "observation[..., 10:13]": "block rotation", "observation[..., 13:16]": "block velocity",
}
_PANDA_PUSH = {
    "observation[..., 0:3]": "end-effector position (m)", "observation[..., 3:6]": "end-effector velocity",
    "observation[..., 6:9]": "block position", "observation[..., 9:12]": "block rotation",
    "observation[..., 12:15]": "block velocity",
}
_LH = {
    "observation[..., 0:3]": "gripper position (m)", "observation[..., 3:5]": "the two finger joints (sum = opening)",
    "observation[..., 5:8]": "gripper velocity x dt",
    "observation[..., 10+15*i : 13+15*i]": "object i position; [13+15*i : 16+15*i] object i minus gripper",
}


@dataclass(frozen=True)
class Card:
    """One task's facts for a heuristic's author.

    Examples:
        >>> CARDS["FetchPush-v4"].milestones
        ('above_prepush_point', 'aligned_behind_block', 'block_at_goal')
    """

    summary: str
    observation: dict
    goal: str
    action: str
    success: str
    milestones: tuple[str, ...]
    notes: str = ""


CARDS: dict[str, Card] = {
    "FetchReach-v4": Card(
        "Move the Fetch gripper to a 3-D goal.",
        {"observation[..., 0:3]": "gripper position (m)", "observation[..., 3:5]": "finger joints",
         "observation[..., 5:8]": "gripper velocity x dt"},
        "desired_goal[..., 0:3]: the target gripper position", _FETCH_ACTION,
        "gripper within 5 cm of the goal at the episode's last step", ("gripper_at_goal",)),
    "FetchPush-v4": Card(
        "Push a 5 cm block on the table to a target on the table (the fingers stay closed).", _FETCH_OBJ,
        "desired_goal[..., 0:3]: the block's target (on the table)", _FETCH_ACTION,
        "block within 5 cm of the target at the last step",
        ("above_prepush_point", "aligned_behind_block", "block_at_goal"),
        "Table top at z = 0.40; a resting block's centre is at z = 0.425. Get behind the block on the line "
        "from the target through the block, lower to block height, push along that line."),
    "FetchPickAndPlace-v4": Card(
        "Pick up a 5 cm block and carry it to a target that may be in the air.", _FETCH_OBJ,
        "desired_goal[..., 0:3]: the block's target", _FETCH_ACTION,
        "block within 5 cm of the target at the last step", ("above_block", "block_grasped", "block_at_goal"),
        "Open above the block, descend, close (the finger sum drops when it holds the block), carry."),
    "FetchSlide-v4": Card(
        "Strike a puck so that it slides on a low-friction table to a target out of reach.", _FETCH_OBJ,
        "desired_goal[..., 0:3]: the puck's target", _FETCH_ACTION,
        "puck within 5 cm of the target at the last step",
        ("above_prepush_point", "aligned_behind_block", "block_at_goal"),
        "The puck keeps sliding after contact: strike once along the target direction, then stay clear."),
    "PandaReach-v3": Card(
        "Move the Panda end effector to a 3-D goal.",
        {"observation[..., 0:3]": "end-effector position (m)", "observation[..., 3:6]": "end-effector velocity"},
        "desired_goal[..., 0:3]: the target position", _PANDA_ACTION3,
        "end effector within 5 cm of the goal (the episode ends on success)", ("gripper_at_goal",)),
    "PandaPush-v3": Card(
        "Push a 4 cm block on the table to a target on the table.", _PANDA_PUSH,
        "desired_goal[..., 0:3]: the block's target (on the table)", _PANDA_ACTION3,
        "block within 5 cm of the target (the episode ends on success)",
        ("above_prepush_point", "aligned_behind_block", "block_at_goal"),
        "Table top at z = 0; a resting block's centre is at z = 0.02."),
    "PandaPickAndPlace-v3": Card(
        "Pick up a 4 cm block and carry it to a target that may be in the air.", _PANDA_OBJ,
        "desired_goal[..., 0:3]: the block's target", _PANDA_ACTION4,
        "block within 5 cm of the target (the episode ends on success)",
        ("above_block", "block_grasped", "block_at_goal")),
    "PandaStack-v3": Card(
        "Stack two 4 cm blocks: block 1 on its target on the table, block 2 on top of it.",
        {**_PANDA_OBJ, "observation[..., 19:22]": "block 2 position"},
        "desired_goal[..., 0:3]: block 1's target; desired_goal[..., 3:6]: block 2's target", _PANDA_ACTION4,
        "the norm of both blocks' offsets from their targets, one 6-vector, under 0.1 m (the episode ends on success)",
        ("block1_grasped", "block1_placed", "block2_grasped", "stacked")),
    "FetchStack-v0": Card(
        "Stack block B on block A: A to its target on the table, then B onto A.", _LH,
        "desired_goal[..., 0:3]: A's target; desired_goal[..., 3:6]: B's target, 5 cm above A's", _FETCH_ACTION,
        "A and B each within 5 cm of their targets at the last step",
        ("blockA_grasped", "blockA_placed", "blockB_grasped", "stacked"),
        "Objects: A is object 0 (observation[..., 10:13]), B is object 1 (observation[..., 25:28]). "
        "Carry with a waypoint: rise, move over, descend; release before the next pick."),
    "FetchClean-v0": Card(
        "Put three blocks into a 22 x 10 cm zone at the table's near edge.", _LH,
        "desired_goal[..., 0:3]: the zone centre (repeated three times in desired_goal[..., 0:9])", _FETCH_ACTION,
        "every block within |dx| < 0.11, |dy| < 0.05, |dz| < 0.02 of the zone centre at the last step",
        ("grasped_0_in", "one_in_zone", "grasped_1_in", "two_in_zone", "grasped_2_in", "all_in_zone"),
        "Objects 0, 1, 2 at observation[..., 10:13], [25:28], [40:43]."),
    "FetchBoxPlace-v0": Card(
        "Take the lid off a box by its handle, then put a block into the box.",
        {**_LH, "observation[..., 40:43]": "box position (centre of its base)"},
        "desired_goal[..., 0:3]: where a block resting on the box floor is", _FETCH_ACTION,
        "block inside the box (|dx|, |dy| < 0.05, |dz| < 0.02 of the goal) at the last step",
        ("handle_grasped", "lid_off", "block_grasped", "block_in_box"),
        "Block: object 0 (observation[..., 10:13]); lid handle: object 1 (observation[..., 25:28]). "
        "Put the lid down 20 cm along +y of the box."),
}

_API = '''Write one Python class `{name}` that subclasses `torchrl_sherpa.heuristics.Heuristic`:

```python
import torch
from torchrl_sherpa.heuristics import Heuristic, exclusive

class {name}(Heuristic):
    condition_names = (...)          # K milestone names, in task order
    action_dim = {action_dim}

    def conditions(self, observation, goal):   # -> bool tensor [..., K]
        return exclusive([c_1, ..., c_K])      # K bool tensors [...]; the latest true one wins
    def act(self, observation, goal, conditions):  # -> float tensor [..., {action_dim}] in [-1, 1]
        ...
```

Rules: every operation must work on any leading batch shape (index with `...`); choose the rule
of each row with `torch.where` (no Python `if` on tensor values, no loop over the batch, no
numpy, no global state); move with proportional control, `(gain * (target - position)).clamp(-1, 1)`;
keep thresholds as constructor arguments with defaults. Answer with the code in one ```python block.'''


def task_card(task: str) -> str:
    """The card of ``task`` as text (``ValueError`` naming the tasks that have one)."""
    if task not in CARDS:
        raise ValueError(f"No task card for {task!r}. Tasks: {', '.join(sorted(CARDS))}.")
    c, spec = CARDS[task], task_spec(task)
    lines = [f"Task {task}: {c.summary}", "Observation `observation` (float tensor, last dimension):"]
    lines += [f"- {k}: {v}" for k, v in c.observation.items()]
    lines += [f"Goal: {c.goal}.", f"Action: {c.action}.", f"Success: {c.success}.",
              f"Episodes last {spec.max_episode_steps} steps.",
              f"Milestones of the built-in heuristic (one condition each, in order): {', '.join(c.milestones)}."]
    if c.notes:
        lines.append(f"Notes: {c.notes}")
    return "\n".join(lines)


def example_task(task: str) -> str:
    """A task of the same suite, other than ``task``, whose built-in heuristic serves as the example."""
    suite = task_spec(task).suite
    order = ["FetchPickAndPlace-v4", "FetchPush-v4", "PandaPickAndPlace-v3", "PandaPush-v3", "FetchReach-v4"]
    return next(t for t in order if t != task and task_spec(t).suite == suite)


def build_prompt(task: str, class_name: str = "GeneratedHeuristic", variant: str = "superior",
                 reference: str | None = None) -> str:
    """The prompt for ``task``: its card, a built-in heuristic of another task as an example, the API.

    ``variant="inferior"`` asks for a deliberately simplified version of ``reference`` (code of
    a working heuristic for the task), as the paper's degraded heuristics are.
    """
    from torchrl_sherpa.heuristics.registry import make_heuristic

    ex = example_task(task)
    example = inspect.getsource(type(make_heuristic(ex)))
    action_dim = 3 if CARDS.get(task, CARDS["FetchReach-v4"]).action.startswith("3") else 4
    parts = [
        "You write a rule-based controller for a robot manipulation task, as batched PyTorch code.",
        task_card(task),
        f"An example: the built-in heuristic of {ex} (it uses helpers of torchrl_sherpa.heuristics.coords; "
        "you may write plain tensor code instead):\n```python\n" + example + "```",
        _API.format(name=class_name, action_dim=action_dim),
    ]
    if variant == "inferior":
        parts.append(
            "Write a deliberately SIMPLIFIED, WEAKER version of the working heuristic below (for example: "
            "slower moves, looser or stricter thresholds, a missing correction), still valid code that "
            "succeeds sometimes:\n```python\n" + (reference or "") + "\n```"
        )
    return "\n\n".join(parts)
