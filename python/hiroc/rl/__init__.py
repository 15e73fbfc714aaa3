"""GRPO for the executor: group and hierarchical advantages, and the PPO-clip loss.

The names load on first use (PEP 562), so `hiroc.rl.config`, which the CLI's parser reads,
does not pull in torch with the loss."""

import importlib

_HOMES = {
    "HierarchicalAdvantages": "hiroc.rl.advantages",
    "group_advantages": "hiroc.rl.advantages",
    "hierarchical_advantages": "hiroc.rl.advantages",
    "LOSS_AGG_MODES": "hiroc.rl.loss",
    "ppo_clip_loss": "hiroc.rl.loss",
}
__all__ = sorted(_HOMES)


def __getattr__(name: str):
    if name not in _HOMES:
        raise AttributeError(f"module 'hiroc.rl' has no attribute {name!r}")
    return getattr(importlib.import_module(_HOMES[name]), name)


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
