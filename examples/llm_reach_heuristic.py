"""A heuristic as an LLM wrote it from the prompt in docs/llm_heuristics.md (FetchReach-v4).

Task description given: "Move the gripper of a Fetch robot to a 3-D goal. Observation: gripper
position at observation[0:3]; goal in desired_goal[0:3]. Action: 4 numbers in [-1, 1], the first
three move the gripper by 5 cm per unit, the fourth opens or closes it."

Use it with:  python recipes/sherpa_sac.py env.task=FetchReach-v4 heuristic.source=examples/llm_reach_heuristic.py:LLMReachHeuristic
"""

import torch

from torchrl_sherpa.heuristics import Heuristic, exclusive


class LLMReachHeuristic(Heuristic):
    """Approach fast while far, slow down near the goal, stop inside it."""

    condition_names = ("near_goal", "at_goal")
    action_dim = 4

    def conditions(self, observation, goal):
        dist = (observation[..., 0:3] - goal[..., 0:3]).norm(dim=-1)
        return exclusive([dist < 0.10, dist < 0.03])

    def act(self, observation, goal, conditions):
        delta = goal[..., 0:3] - observation[..., 0:3]
        near, at = conditions.unbind(-1)
        gain = torch.where(near.unsqueeze(-1), torch.full_like(delta, 10.0), torch.full_like(delta, 20.0))
        move = (gain * delta).clamp(-1.0, 1.0)
        move = torch.where(at.unsqueeze(-1), 0.5 * move, move)
        return torch.cat([move, torch.zeros_like(move[..., :1])], dim=-1)
