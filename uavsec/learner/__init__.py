"""SCTPD learner (paper Section III, Algorithm 1): batched MADDPG, replay buffer, policy files."""
from .buffer import Batch, ReplayBuffer
from .maddpg import MADDPG, Policy, load_policy, safe_torch_load
from .networks import StackedActor, StackedCritic, StackedNet

__all__ = ["Batch", "ReplayBuffer", "MADDPG", "Policy", "load_policy", "safe_torch_load",
           "StackedActor", "StackedCritic", "StackedNet"]
