"""The environment (paper Section III-A): :mod:`uavsec.env.core` (the vectorised slot) and
:mod:`uavsec.env.pz_env` (its PettingZoo ``ParallelEnv`` wrapper).

``from uavsec.env import SecureUavEnv`` is the public path; the class is defined in :mod:`uavsec.env.core`.
"""
from .core import ACT_DIM, NUM_SCALARS, SecureUavEnv, SlotRecord

__all__ = ["ACT_DIM", "NUM_SCALARS", "SecureUavEnv", "SlotRecord"]
