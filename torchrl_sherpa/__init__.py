"""torchrl_sherpa: SHERPA (Segmented Heuristic Experience Relay for Policy Assistance) on TorchRL."""

from torchrl_sherpa.envs.registration import register_long_horizon_envs
from torchrl_sherpa.injection import StepwiseInjectionPolicy
from torchrl_sherpa.relay import ACTOR, HEURISTIC, RelayPolicy
from torchrl_sherpa.replay import SourceSplitReplayBuffer, make_source_buffers

__version__ = "0.1.0"

register_long_horizon_envs()  # FetchStack-v0, FetchClean-v0, FetchBoxPlace-v0

__all__ = [
    "ACTOR",
    "HEURISTIC",
    "RelayPolicy",
    "SourceSplitReplayBuffer",
    "StepwiseInjectionPolicy",
    "make_source_buffers",
    "__version__",
]
