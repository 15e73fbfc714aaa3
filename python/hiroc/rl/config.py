"""The RL stage's settings (the `rl` section of a preset) and the variants it can run.

Variants (the HiRoC paper, RL Tuning and Ablation Study; docs/reference/rl.md):

    hiroc       advantage-level integration: A = w_t A_task + w_s A_sub (the paper)
    loss-sum    the two GRPO losses summed: L(A_task) + L(A_sub)
    no-local    w/oL: A = A_task, planner in the loop
    no-global   w/oG: A = A_sub, planner in the loop
    no-planner  w/oP: flat GRPO on the global instruction (SimpleVLA-RL), the flat-SFT executor
    no-align    the cold start: HiRoC's advantage, planner subgoals, but the flat-SFT executor
    tgrpo       TGRPO: A_it = alpha_step * step-level + alpha_traj * trajectory-level advantage
"""

from __future__ import annotations

from dataclasses import dataclass

VARIANTS = ("hiroc", "loss-sum", "no-local", "no-global", "no-planner", "no-align", "tgrpo")
# which SFT'd executor each variant starts from, and whether the planner writes its text
FLAT_EXECUTOR = ("no-planner", "no-align")
NO_PLANNER = ("no-planner",)
# "outcome" keeps groups whose success rate is strictly between 0 and 1 (DAPO, SimpleVLA-RL);
# "signal" keeps groups with any non-zero advantage; "auto": outcome for every variant with a
# task-level term, signal for no-global (its only signal is the subgoal score); "off" keeps all
DYNAMIC_SAMPLING = ("auto", "outcome", "signal", "off")
# how the PPO loss weighs tokens: each executed token equally (veRL's token-mean), or each
# trajectory equally (its tokens share 1 / its token count), so long failures do not outweigh
# short successes
LOSS_WEIGHTING = ("token", "trajectory")
# S_i: the fraction of the plan the tracker saw completed ("progress"), or that with 1 on
# success ("progress+outcome"); the first keeps the outcome out of the local term
SUBGOAL_SCORES = ("progress", "progress+outcome")


@dataclass
class RlConfig:
    variant: str = "hiroc"
    epochs: int = 200
    group_size: int = 8  # G trajectories per (task, init state)
    num_envs: int = 64  # envs per worker (rank); num_envs / group_size groups an epoch
    replan_every: int = 20  # policy calls between planner queries (the paper's 20)
    temperature: float = 1.6  # executor sampling temperature in rollouts (SimpleVLA-RL)
    num_noop: int = 10  # LIBERO's no-op steps at the start of every episode, on top of max_steps
    max_steps: int | None = None  # policy steps after the no-ops; None: the suite's (220/.../520)
    actions_per_call: int | None = None  # of each chunk's actions, run this many (None: all)
    lr: float = 2e-5
    weight_decay: float = 0.01
    grad_clip: float = 1.0
    clip_low: float = 0.2
    clip_high: float = 0.28
    loss_weighting: str = "token"  # LOSS_WEIGHTING
    ppo_epochs: int = 1  # passes over each update's batch
    minibatches: int = 4  # optimizer steps per pass (every rank takes the same number)
    # batches of num_envs episodes gathered per update (the paper's 16 rollout epochs)
    rollout_epochs: int = 1
    dynamic_sampling: str = "auto"  # DYNAMIC_SAMPLING
    # dynamic sampling refills: an update gathers batches until it holds rollout_epochs x groups
    # kept groups, or until this many batches (None: 2 x rollout_epochs)
    max_rollout_batches: int | None = None
    weight_scope: str = "group"  # K and L averaged per group (the paper) or over the batch
    subgoal_score: str = "progress"  # SUBGOAL_SCORES
    # w_s of the combined advantage set by hand (None: the paper's K / (K + L), about 0.05 with
    # the CPU presets' episode lengths); for studying the local term's weight
    local_weight: float | None = None
    # stop once this many env steps were rolled out (None: run all epochs): variants compared
    # at equal env steps
    env_step_budget: int | None = None
    tgrpo_alpha_step: float = 1.0
    tgrpo_alpha_traj: float = 1.0
    eval_every: int = 10  # epochs between evaluations on the fixed init states (0: never)
    eval_trials: int = 50  # fixed init states per task in those evaluations (LIBERO: all 50)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown variant {self.variant!r}; choose {', '.join(VARIANTS)}")
        for name, allowed in (
            ("dynamic_sampling", DYNAMIC_SAMPLING),
            ("loss_weighting", LOSS_WEIGHTING),
            ("subgoal_score", SUBGOAL_SCORES),
            ("weight_scope", ("group", "batch")),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"{name} must be one of {', '.join(allowed)}, got {getattr(self, name)!r}"
                )
        if self.group_size < 1 or self.num_envs % self.group_size:
            raise ValueError(
                f"num_envs ({self.num_envs}) must be a multiple of group_size ({self.group_size})"
            )
        for name in ("epochs", "replan_every", "ppo_epochs", "minibatches", "rollout_epochs"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.actions_per_call is not None and self.actions_per_call < 1:
            raise ValueError(f"actions_per_call must be >= 1, got {self.actions_per_call}")
        if self.local_weight is not None and not self.local_weight >= 0:
            raise ValueError(f"local_weight must be >= 0, got {self.local_weight}")
        if self.env_step_budget is not None and self.env_step_budget < 1:
            raise ValueError(f"env_step_budget must be >= 1, got {self.env_step_budget}")
        if self.temperature <= 0:
            raise ValueError(f"temperature must be > 0, got {self.temperature}")

        if self.max_rollout_batches is not None and self.max_rollout_batches < self.rollout_epochs:
            raise ValueError(
                f"max_rollout_batches ({self.max_rollout_batches}) must be >= rollout_epochs "
                f"({self.rollout_epochs})"
            )

    @property
    def groups(self) -> int:
        """Groups in one batch of num_envs episodes."""
        return self.num_envs // self.group_size

    @property
    def batch_cap(self) -> int:
        """The most batches one update gathers (dynamic sampling refills up to it)."""
        return self.max_rollout_batches or 2 * self.rollout_epochs

    @property
    def sampling_rule(self) -> str:
        """The dynamic-sampling rule in force ("auto" resolved for the variant)."""
        if self.dynamic_sampling != "auto":
            return self.dynamic_sampling
        return "signal" if self.variant == "no-global" else "outcome"

    @property
    def uses_planner(self) -> bool:
        return self.variant not in NO_PLANNER

    @property
    def executor_conditioning(self) -> str:
        """The SFT'd executor the variant starts from."""
        return "instruction" if self.variant in FLAT_EXECUTOR else "subgoal"
