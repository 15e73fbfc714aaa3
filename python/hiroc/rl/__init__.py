"""GRPO for the executor: group and hierarchical advantages, and the PPO-clip loss."""

from hiroc.rl.advantages import HierarchicalAdvantages, group_advantages, hierarchical_advantages
from hiroc.rl.loss import LOSS_AGG_MODES, ppo_clip_loss

__all__ = [
    "LOSS_AGG_MODES",
    "HierarchicalAdvantages",
    "group_advantages",
    "hierarchical_advantages",
    "ppo_clip_loss",
]
