"""Hierarchical GRPO: rollouts with the planner in the loop, each variant's advantage against
the paper's formulas, dynamic sampling, the update, checkpoints that resume exactly, the CLI, and
two gloo ranks that take the same step as one process; the planner's on-policy refinement on
those rollouts (DAgger)."""

import dataclasses
import json
import os
import socket

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp
from conftest import end_spawned_rank, start_spawned_rank

from hiroc.cli import main
from hiroc.config import load_preset
from hiroc.data import ExecutorDataset, generate, load_task_demos, planner_samples, task_path
from hiroc.evaluation import episode_outcomes, fixed_state_episodes
from hiroc.models.executor import ExecutorConfig
from hiroc.models.planner import PlannerConfig
from hiroc.rl.config import VARIANTS, RlConfig
from hiroc.rl.credit import kept_groups, subgoal_scores, variant_advantages
from hiroc.rl.rollout import ORACLE, Rollout, RolloutWorker
from hiroc.rl.trainer import Part, _update, batch_groups, gather, samples, train_rl
from hiroc.sim import TaskEnv, load_init_states
from hiroc.sim.init_states import TRAINING_STREAMS, training_seed
from hiroc.tokenizer import ActionTokenizer
from hiroc.train import (
    ExecutorSftConfig,
    PlannerSftConfig,
    planner_dagger,
    train_executor,
    train_planner,
)
from hiroc.train.loop import load_checkpoint
from hiroc.train.trained import load_executor, load_planner

SMALL = dict(d_model=32, n_layers=1, n_heads=2)
SMALL_EXECUTOR = dict(SMALL, channels=16, keypoints=8)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A planner, a subgoal executor and a flat executor, briefly trained on 32px demos."""
    root = tmp_path_factory.mktemp("rl")
    data = root / "data"
    generate("spatial", 1, data, task_ids=[0, 1], camera_size=32)
    files = [task_path(data, "spatial", t) for t in (0, 1)]
    samples = [s for f in files for s in planner_samples(load_task_demos(f), replan_every=2)]
    train_planner(
        samples,
        PlannerSftConfig(model=PlannerConfig(**SMALL), steps=2),
        run_dir=root / "planner",
    )
    action_tok = ActionTokenizer.load(files[0].parent / "action_stats.json")
    for cond in ("subgoal", "instruction"):
        train_executor(
            ExecutorDataset(files, cond),
            action_tok,
            ExecutorSftConfig(model=ExecutorConfig(**SMALL_EXECUTOR), steps=2),
            run_dir=root / cond,
        )
    return root


TASKS = [0, 1]


def _cfg(**kw) -> RlConfig:
    base = dict(
        epochs=2, num_envs=4, group_size=2, replan_every=2, max_steps=26,
        num_noop=2, minibatches=2, eval_every=0, dynamic_sampling="off", lr=1e-3,
    )  # fmt: skip
    return RlConfig(**{**base, **kw})


def test_rollout_records_the_paper_quantities(runs):
    ex, pl = load_executor(runs / "subgoal"), load_planner(runs / "planner")
    worker = RolloutWorker("spatial", ex, pl, _cfg())
    r = worker.collect([0, 0, 1, 1], [3, 3, 5, 5], seed=7)
    calls = worker.max_calls()
    assert calls == 4  # 26 policy steps (the 2 no-ops come on top) / 8, rounded up
    assert r.bins.shape == (4, calls, 8, 7) and r.agentview.shape == (4, calls, 32, 32, 3)
    assert r.call_mask[:, 0].all() and (r.calls == r.call_mask.sum(1)).all()
    assert ((r.steps <= 2 + 26) & (r.steps > 2)).all()
    # the executed mask counts exactly the policy steps taken
    assert (r.executed.sum((1, 2)) == r.steps - 2).all()
    assert (r.executed.any(2) == r.call_mask).all()
    assert ((r.subgoal_score >= 0) & (r.subgoal_score <= 1)).all()
    assert (r.num_subgoals >= 1).all()  # the planner issued at least one subgoal
    assert all(t for row, m in zip(r.texts, r.call_mask) for t, ok in zip(row, m) if ok)
    assert set(r.timings) == {"env", "planner", "executor"}
    # the recorded log-probs are the policy's, recomputed on the recorded inputs
    i, c = np.nonzero(r.call_mask)
    batch = ex.model.encode_inputs(
        {"agentview": r.agentview[i, c], "eye_in_hand": r.eye_in_hand[i, c],
         "proprio": r.proprio[i, c]},
        [r.texts[a][b] for a, b in zip(i, c)], ex.tokenizer,
    )  # fmt: skip
    logp = ex.model.log_prob(batch, torch.as_tensor(r.bins[i, c]), temperature=1.6)
    np.testing.assert_allclose(
        logp.detach().numpy(), r.log_probs[i, c].reshape(len(i), 56), atol=1e-4
    )
    # same seed, same rollout; another seed samples other actions
    again = worker.collect([0, 0, 1, 1], [3, 3, 5, 5], seed=7)
    assert np.array_equal(again.bins, r.bins) and np.array_equal(again.steps, r.steps)
    other = worker.collect([0, 0, 1, 1], [3, 3, 5, 5], seed=8)
    assert not np.array_equal(other.bins, r.bins)


def test_rendering_only_the_looked_at_steps_changes_nothing(runs):
    # a video renders every step; a plain rollout only the steps a policy call looks at
    worker = RolloutWorker(
        "spatial", load_executor(runs / "instruction"), None, _cfg(variant="no-planner")
    )
    plain = worker.collect([0, 1], [3, 5], seed=4)
    video = worker.collect([0, 1], [3, 5], seed=4, video=True)
    for key in ("bins", "steps", "agentview", "eye_in_hand", "proprio", "call_mask"):
        assert np.array_equal(getattr(plain, key), getattr(video, key)), key
    assert video.frames.shape[1] == 2 + worker.step_limit() + 1
    # a step limit that is not a whole number of chunks still ends the episodes (and the video)
    short = RolloutWorker(
        "spatial",
        load_executor(runs / "instruction"),
        None,
        _cfg(variant="no-planner", max_steps=23),
    )
    r = short.collect([0, 1], [3, 5], seed=4, video=True)
    assert (r.steps <= 2 + 23).all() and r.frames.shape[1] == 2 + 24


def test_fewer_actions_per_call_and_sampled_init_states(runs):
    ex = load_executor(runs / "instruction")
    worker = RolloutWorker("spatial", ex, None, _cfg(variant="no-planner", actions_per_call=3))
    assert worker.max_calls() == 9  # ceil(26 / 3)
    r = worker.collect([0, 1], init_seeds=[11, 12], seed=4)
    assert not r.executed[:, :, 3:].any()  # the rest of each chunk never ran
    assert (r.init_states == -1).all() and r.init_seeds.tolist() == [11, 12]
    with pytest.raises(ValueError, match="exactly one"):
        worker.collect([0], init_states=[0], init_seeds=[1])
    with pytest.raises(ValueError, match="exceeds the executor's chunk"):
        RolloutWorker("spatial", ex, None, _cfg(variant="no-planner", actions_per_call=9))


def test_rl_groups_never_start_from_an_evaluation_state():
    """RL groups, and every other training stream (the planner's DAgger rollouts), start from
    object poses that none of the 50 fixed evaluation states has."""
    cfg = _cfg(num_envs=8, group_size=2)
    world = TaskEnv("spatial", 0)
    fixed = [world.reset(init_state=i)["object_poses"][:, :3] for i in range(50)]
    seeds = [k for t, k in batch_groups("spatial", cfg, TASKS, 0, 0, 1) if t == 0]
    streams = [training_seed("spatial", 0, i, s) for s in TRAINING_STREAMS for i in range(3)]
    assert len(set(streams)) == len(streams)
    for k in seeds + streams:
        poses = world.reset(seed=k)["object_poses"][:, :3]
        assert min(np.abs(poses - f).max() for f in fixed) > 1e-3
    assert load_init_states("spatial", 0).shape[0] == 50


def test_rollouts_record_every_planner_query(runs):
    ex, pl = load_executor(runs / "subgoal"), load_planner(runs / "planner")
    cfg = _cfg()
    worker = RolloutWorker("spatial", ex, pl, cfg)
    r = worker.collect([0, 1, 1], init_seeds=[5, 6, 7], seed=3, plan_queries=True)
    asked = [(i, c) for i in range(3) for c in range(0, r.calls[i], cfg.replan_every)]
    assert [(q.episode, q.call) for q in r.plan_queries] == sorted(asked, key=lambda x: x[::-1])
    plans = [TaskEnv("spatial", t).spec.subgoals for t in (0, 1, 1)]
    for q in r.plan_queries:
        assert q.said == r.texts[q.episode][q.call]  # what the executor was given
        assert q.tracked in (*plans[q.episode], "")
        assert q.views.shape == (2, 32, 32, 3)
        np.testing.assert_array_equal(q.views[0], r.agentview[q.episode, q.call])
    # the first query of an episode has no previous subgoal; a later one has the last one said
    first = [q for q in r.plan_queries if q.call == 0]
    assert all(q.tracked == plans[q.episode][0] for q in first)
    oracle = RolloutWorker("spatial", ex, ORACLE, cfg).collect(
        [0], init_seeds=[5], seed=3, plan_queries=True
    )
    assert all(q.said == q.tracked for q in oracle.plan_queries)
    with pytest.raises(ValueError, match="needs a planner"):
        RolloutWorker("spatial", ex, None, _cfg(variant="no-planner")).collect(
            [0], init_seeds=[5], plan_queries=True
        )


def test_the_planner_refines_on_its_own_rollouts(runs, tmp_path, monkeypatch):
    ex, pl = load_executor(runs / "subgoal"), load_planner(runs / "planner")
    data = runs / "data"
    demos = [
        s for t in (0, 1) for s in planner_samples(load_task_demos(task_path(data, "spatial", t)))
    ]
    sft = PlannerSftConfig(model=PlannerConfig(**SMALL), steps=2, batch_size=8)
    dagger = planner_dagger.DaggerSettings(rounds=2, episodes=3, steps=2)
    out = tmp_path / "dagger"
    refined = planner_dagger.refine_planner(
        "spatial", ex, pl, demos, sft, _cfg(), TASKS, dagger, out
    )
    rounds = json.loads((out / "rounds.json").read_text())
    assert [r["round"] for r in rounds] == [0, 1]
    assert all(r["episodes"] == 3 and r["queries"] > 0 for r in rounds)
    assert all(0 <= r["closed_loop_accuracy"] <= 1 for r in rounds)
    samples, _ = planner_dagger._load_round(out / "rounds" / "1" / "queries.npz")
    plans = {s for t in TASKS for s in TaskEnv("spatial", t).spec.subgoals}
    assert {s.label for s in samples} <= plans  # labelled by the tracker
    # round 1 starts where round 0's init states end, in the planner's own stream
    assert f"/{training_seed('spatial', 1, 2, 'planner')}" in {
        s.episode[s.episode.rindex("/"):] for s in samples
    }  # fmt: skip
    # fine-tuned from the SFT planner: its weights moved, and the loaded folder is the last round
    before, after = pl.model.state_dict(), refined.model.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before)
    last = load_planner(out / "rounds" / "1").model.state_dict()
    assert all(torch.equal(last[k], after[k]) for k in last)
    # a rerun reads every round back: no rollout, the same planner
    monkeypatch.setattr(planner_dagger, "query_samples", lambda *a, **k: pytest.fail("rolled out"))
    again = planner_dagger.refine_planner(
        "spatial", ex, pl, demos, sft, _cfg(), TASKS, dagger, out
    ).model.state_dict()
    assert all(torch.equal(again[k], after[k]) for k in again)
    other = dataclasses.replace(dagger, episodes=4)
    with pytest.raises(ValueError, match="ran 3 episodes, not 4"):
        planner_dagger.refine_planner("spatial", ex, pl, demos, sft, _cfg(), TASKS, other, out)
    with pytest.raises(ValueError, match="rounds must be a positive integer"):
        planner_dagger.DaggerSettings(rounds=0)


def test_a_short_batch_and_greedy_evaluation(runs):
    ex = load_executor(runs / "instruction")
    worker = RolloutWorker("spatial", ex, None, _cfg(variant="no-planner"))
    r = worker.collect([1], [0], greedy=True, record=False)
    assert r.num_trajectories == 1 and r.bins is None
    assert r.texts[0][0] == worker.pool.instructions[0]  # no planner: the instruction
    res = fixed_state_episodes(worker, [0, 1], trials=3)
    assert {t: v["trials"] for t, v in res.items()} == {0: 3, 1: 3}
    assert fixed_state_episodes(worker, [0, 1], trials=3) == res  # greedy: deterministic


def test_episode_outcomes_pair_up_task_by_task():
    tasks = [{"task_id": 3, "episodes": [True, False]}, {"task_id": 1, "episodes": [False]}]
    assert episode_outcomes({"tasks": tasks}) == [False, True, False]  # task 1 first


def _rollout(success, score, k, calls, group_size, c=3) -> Rollout:
    n = len(success)
    mask = np.arange(c)[None] < np.asarray(calls)[:, None]
    progress = np.zeros((n, c), np.float32)
    progress[:, 0] = np.asarray(score) * 2
    return Rollout(
        task_ids=np.zeros(n, int), init_states=np.zeros(n, int), init_seeds=np.full(n, -1),
        success=np.asarray(success, bool), subgoal_score=np.asarray(score, float),
        num_subgoals=np.asarray(k, float), calls=np.asarray(calls), steps=np.asarray(calls) * 8,
        call_mask=mask, executed=np.repeat(mask[:, :, None], 8, 2), call_progress=progress,
        texts=[[""] * c] * n,
    )  # fmt: skip


def _std(x):
    g = np.asarray(x, float).reshape(-1, 2)
    return ((g - g.mean(1, keepdims=True)) / (g.std(1, keepdims=True) + 1e-6)).ravel()


def test_each_variant_uses_its_advantage():
    r = _rollout([1, 0, 0, 0], [1.0, 0.5, 0.25, 0.75], [4, 3, 2, 3], [2, 3, 3, 3], 2)
    task, sub = _std(r.success), _std(r.subgoal_score)
    # the paper's weights, K and L averaged over each group's N trajectories
    k = np.repeat(r.num_subgoals.reshape(-1, 2).mean(1), 2)
    length = np.repeat(r.calls.reshape(-1, 2).mean(1), 2)
    w_t, w_s = (k + length) / length, k / (k + length)
    expect = {
        "hiroc": [w_t * task + w_s * sub],
        "no-align": [w_t * task + w_s * sub],
        "loss-sum": [task, sub],
        "no-local": [task],
        "no-planner": [task],
        "no-global": [sub],
    }
    for variant, terms in expect.items():
        got, stats = variant_advantages(r, _cfg(variant=variant))
        assert len(got) == len(terms), variant
        for a, want in zip(got, terms):
            np.testing.assert_allclose(a, np.where(r.call_mask, want[:, None], 0), atol=1e-9)
        assert "adv/mean" in stats
    (a,), _ = variant_advantages(r, _cfg(variant="tgrpo", tgrpo_alpha_step=0.5))
    step = np.zeros((4, 3))
    step[:, 0] = _std(r.call_progress[:, 0])
    step[2:, 2] = _std(r.call_progress[2:, 2])  # both running (both zero: no signal)
    np.testing.assert_allclose(a, np.where(r.call_mask, 0.5 * step + task[:, None], 0), atol=1e-9)
    assert set(VARIANTS) == set(expect) | {"tgrpo"}


def test_dynamic_sampling_drops_groups_without_signal():
    # group 0: all fail, subgoal scores differ; group 1: all succeed, equal scores
    r = _rollout([0, 0, 1, 1], [0.2, 0.6, 1.0, 1.0], [2, 2, 4, 4], [3, 3, 2, 2], 2)
    hiroc = _cfg(variant="hiroc", dynamic_sampling="signal")
    adv, _ = variant_advantages(r, hiroc)
    assert kept_groups(r, adv, hiroc).tolist() == [True, True, False, False]
    flat = _cfg(variant="no-local", dynamic_sampling="signal")
    adv, _ = variant_advantages(r, flat)
    assert kept_groups(r, adv, flat).tolist() == [False] * 4
    outcome = _cfg(dynamic_sampling="outcome")
    assert not kept_groups(r, adv, outcome).any()
    assert kept_groups(r, adv, _cfg(dynamic_sampling="off")).all()
    # auto: the outcome rule wherever a task-level term exists, the signal rule for no-global
    assert _cfg(dynamic_sampling="auto").sampling_rule == "outcome"
    assert _cfg(variant="no-global", dynamic_sampling="auto").sampling_rule == "signal"


def test_the_subgoal_score_leaves_the_outcome_out_unless_asked():
    r = _rollout([1, 0], [0.75, 0.5], [4, 3], [2, 3], 2)
    assert subgoal_scores(r, _cfg()).tolist() == [0.75, 0.5]
    assert subgoal_scores(r, _cfg(subgoal_score="progress+outcome")).tolist() == [1.0, 0.5]


def _parts(rollouts, cfg):
    out = []
    for r in rollouts:
        adv, stats = variant_advantages(r, cfg)
        out.append(Part(r, adv, kept_groups(r, adv, cfg), stats))
    return out


def test_update_batches_weigh_executed_tokens_per_token_or_per_trajectory():
    r = _rollout([1, 0], [1.0, 0.5], [4, 3], [1, 3], 2)
    r.executed[1, 2, 4:] = False  # the last call of trajectory 1 ran half its chunk
    r.agentview = np.zeros((2, 3, 8, 8, 3), np.uint8)
    r.eye_in_hand, r.proprio = r.agentview.copy(), np.zeros((2, 3, 8), np.float32)
    r.bins, r.log_probs = np.zeros((2, 3, 8, 7), int), np.zeros((2, 3, 8, 7), np.float32)
    cfg = _cfg(dynamic_sampling="off")
    s = samples(_parts([r], cfg), cfg, 7)
    assert s.count == 4 and s.weights.shape == (4, 56)
    assert (s.weights[-1, 28:] == 0).all() and (s.weights[-1, :28] > 0).all()
    # token weighting: every executed token alike; trajectory weighting: 1 / its token count
    assert np.allclose(s.weights[s.weights > 0], 1.0)
    t = samples(_parts([r], cfg), dataclasses.replace(cfg, loss_weighting="trajectory"), 7)
    first, second = t.weights[0].sum(), t.weights[1:].sum()
    assert np.isclose(first, second)  # 56 tokens against 140: each trajectory counts once


def test_dynamic_sampling_refills_up_to_the_cap(runs):
    ex, pl = load_executor(runs / "subgoal"), load_planner(runs / "planner")
    worker = RolloutWorker("spatial", ex, pl, _cfg())
    # an untrained executor never succeeds: the outcome rule keeps no group, so gathering goes
    # on to the cap; with the rule off the first rollout_epochs batches suffice
    strict = _cfg(dynamic_sampling="outcome", rollout_epochs=1, max_rollout_batches=3)
    parts, _ = gather(worker, "spatial", strict, TASKS, 0, seed=1)
    assert len(parts) == 3 and not any(p.keep.any() for p in parts)
    assert samples(parts, strict, 7).count == 0
    parts, _ = gather(worker, "spatial", _cfg(rollout_epochs=2), TASKS, 0, seed=1)
    assert len(parts) == 2 and all(p.keep.all() for p in parts)
    # the batches cover different training init states
    seeds = [set(p.rollout.init_seeds.tolist()) for p in parts]
    assert not seeds[0] & seeds[1]


def test_batch_groups_split_over_ranks():
    cfg = _cfg(num_envs=8, group_size=2)
    one = batch_groups("spatial", dataclasses.replace(cfg, num_envs=16), TASKS, 3, 0, 1)
    two = batch_groups("spatial", cfg, TASKS, 3, 0, 2)
    assert one == two and len(two) == 8
    assert {t for t, _ in two} == {0, 1} and batch_groups("spatial", cfg, TASKS, 3, 0, 2) == two
    assert batch_groups("spatial", cfg, TASKS, 4, 0, 2) != two
    assert batch_groups("spatial", cfg, TASKS, 3, 1, 2) != two


def test_config_errors():
    with pytest.raises(ValueError, match="unknown variant"):
        RlConfig(variant="ppo")
    with pytest.raises(ValueError, match="multiple of group_size"):
        RlConfig(num_envs=10, group_size=4)
    for name in ("tiny", "small", "paper"):
        assert load_preset(name, "rl").epochs >= 1


def test_training_resumes_exactly_and_logs(runs, tmp_path):
    cfg = _cfg(eval_every=2, eval_trials=1)
    whole = tmp_path / "whole"
    history = train_rl("spatial", load_executor(runs / "subgoal"), load_planner(runs / "planner"),
                       cfg, TASKS, whole)  # fmt: skip
    assert [h["epoch"] for h in history] == [0, 1] and "eval/success" in history[1]
    assert history[1]["update/steps"] == 2 and history[1]["env_steps"] > history[0]["env_steps"]
    assert {"loss/approx_kl", "loss/clip_frac_high", "rollout/batches"} <= set(history[1])
    lines = (whole / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["epoch"] for x in lines] == [0, 1]
    assert list((whole / "tb").glob("events.*"))
    # one epoch, "killed", then resumed: the same model as the uninterrupted run
    part = tmp_path / "part"
    pl = load_planner(runs / "planner")
    train_rl("spatial", load_executor(runs / "subgoal"), pl, dataclasses.replace(cfg, epochs=1),
             TASKS, part)  # fmt: skip
    assert load_checkpoint(part)["step"] == 1
    ex = load_executor(runs / "subgoal")
    resumed = train_rl("spatial", ex, pl, cfg, TASKS, part)
    assert [h["rollout/success"] for h in resumed] == [h["rollout/success"] for h in history]
    final = load_executor(whole)
    for a, b in zip(final.model.state_dict().values(), ex.model.state_dict().values()):
        assert torch.equal(a, b)
    assert load_executor(part).conditioning == "subgoal"  # an RL run loads as an executor
    with pytest.raises(ValueError, match="no-local"):
        train_rl("spatial", ex, pl, dataclasses.replace(cfg, variant="no-local"), TASKS, part)
    with pytest.raises(ValueError, match="other settings"):
        train_rl("spatial", ex, pl, cfg, [0], part)  # the tasks are part of the run's settings


def test_variants_check_their_executor(runs, tmp_path):
    flat, pl = load_executor(runs / "instruction"), load_planner(runs / "planner")
    with pytest.raises(ValueError, match="subgoal-conditioned"):
        train_rl("spatial", flat, pl, _cfg(), TASKS, tmp_path)
    with pytest.raises(ValueError, match="needs a planner"):
        train_rl("spatial", flat, None, _cfg(variant="no-align"), TASKS, tmp_path)
    with pytest.raises(ValueError, match="task_ids must be ids in 0..9"):
        train_rl("spatial", flat, pl, _cfg(variant="no-align"), [12], tmp_path)


def test_cli_runs_each_kind_of_variant(runs, tmp_path, capsys):
    preset = tmp_path / "p.yaml"
    preset.write_text(
        "run: {task_ids: [0]}\n"
        "rl: {epochs: 1, num_envs: 2, group_size: 2, max_steps: 18, num_noop: 2,"
        " eval_every: 1, eval_trials: 1}\n"
    )
    common = ["rl", "--suite", "spatial", "--config", str(preset)]
    for variant, executor, tasks in (("loss-sum", "subgoal", []),
                                     ("no-planner", "instruction", []),
                                     ("tgrpo", "subgoal", ["--tasks", "1"])):  # fmt: skip
        out = tmp_path / variant
        argv = [*common, "--variant", variant, "--executor", str(runs / executor), *tasks]
        if variant != "no-planner":
            argv += ["--planner", str(runs / "planner")]
        assert main([*argv, "--out", str(out)]) == 0
        shown = f"tasks [{tasks[-1] if tasks else 0}]"  # the preset's run.task_ids, or --tasks
        assert f"{variant}: 1 epochs on 1 rank(s), {shown}" in capsys.readouterr().out
    assert main([*common, "--executor", str(runs / "subgoal"), "--out", str(tmp_path / "x")]) == 2
    assert "needs --planner" in capsys.readouterr().err
    alone = tmp_path / "rl_only.yaml"
    alone.write_text("rl: {epochs: 1}\n")
    argv = ["rl", "--suite", "spatial", "--config", str(alone), "--variant", "no-planner"]
    assert main([*argv, "--executor", str(runs / "instruction"), "--out", str(tmp_path / "z")]) == 2
    assert "give --tasks, or a run section" in capsys.readouterr().err
    bad = tmp_path / "bad_tasks.yaml"  # a run section with a wrong id: its own error, no hint
    bad.write_text("run: {task_ids: [12]}\nrl: {epochs: 1}\n")
    argv[4] = str(bad)
    assert main([*argv, "--executor", str(runs / "instruction"), "--out", str(tmp_path / "z")]) == 2
    err = capsys.readouterr().err
    assert "task_ids must be ids in 0..9" in err and "give --tasks" not in err
    assert main([*common, "--executor", str(tmp_path / "nothing"), "--planner", "p",
                 "--out", str(tmp_path / "y")]) == 2  # fmt: skip
    assert "no checkpoint" in capsys.readouterr().err


# ---- two gloo ranks ----


def _synthetic_rollout(n: int, seed: int) -> tuple[Rollout, list[np.ndarray]]:
    rng = np.random.default_rng(seed)
    c = 3
    r = _rollout(rng.integers(0, 2, n), rng.random(n), np.full(n, 2), np.full(n, c), 2, c)
    r.agentview = rng.integers(0, 255, (n, c, 16, 16, 3), dtype=np.uint8)
    r.eye_in_hand = rng.integers(0, 255, (n, c, 16, 16, 3), dtype=np.uint8)
    r.proprio = rng.standard_normal((n, c, 8)).astype(np.float32)
    r.bins = rng.integers(0, 256, (n, c, 8, 7))
    r.log_probs = np.full((n, c, 8, 7), np.log(1 / 256), np.float32)
    r.texts = [["pick up the bowl"] * c for _ in range(n)]
    return r, [rng.standard_normal((n, c))]


def _ddp_worker(rank: int, world: int, port: int, executor_dir: str, out: str) -> None:
    import torch.distributed as dist

    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    if world > 1:
        start_spawned_rank()
        dist.init_process_group("gloo", rank=rank, world_size=world)
    ex = load_executor(executor_dir)
    model = ex.model
    ddp = torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model
    # plain SGD: Adam's normalization would blow float-summation noise in near-zero gradients
    # up to lr-sized differences
    opt = torch.optim.SGD(model.parameters(), lr=0.1)
    r, adv = _synthetic_rollout(8, seed=0)
    per = 8 // world
    mine = slice(rank * per, (rank + 1) * per)
    part = dataclasses.replace(
        r, **{f.name: getattr(r, f.name)[mine] for f in dataclasses.fields(r)
              if f.name != "timings" and getattr(r, f.name) is not None},
    )  # fmt: skip
    cfg = _cfg(minibatches=1)
    s = samples([Part(part, [a[mine] for a in adv], np.ones(per, bool), {})], cfg, 7)
    for step in range(2):
        _update(model, ddp, opt, ex, s, cfg, np.random.default_rng(step))
        flat = torch.cat([p.detach().flatten() for p in model.parameters()])
        torch.save(flat, f"{out}/w{world}_r{rank}_s{step}.pt")
    if world > 1:
        dist.destroy_process_group()
        end_spawned_rank()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_gloo_ranks_match_one_process(runs, tmp_path):
    ex = str(runs / "subgoal")
    mp.spawn(_ddp_worker, args=(2, _free_port(), ex, str(tmp_path)), nprocs=2)
    _ddp_worker(0, 1, 0, ex, str(tmp_path))
    for step in range(2):
        r0 = torch.load(tmp_path / f"w2_r0_s{step}.pt")
        r1 = torch.load(tmp_path / f"w2_r1_s{step}.pt")
        one = torch.load(tmp_path / f"w1_r0_s{step}.pt")
        assert torch.equal(r0, r1)  # identical parameters on every rank after each step
        torch.testing.assert_close(r0, one, atol=2e-5, rtol=1e-4)  # = one process, whole batch


@pytest.mark.slow
def test_torchrun_two_ranks_runs_the_cli(runs, tmp_path, micro_preset):
    import subprocess
    import sys

    preset = tmp_path / "p.yaml"
    preset.write_text(
        "run: {task_ids: [0, 1]}\n"
        "rl: {epochs: 2, num_envs: 2, group_size: 2, max_steps: 18,"
        " num_noop: 2, minibatches: 1, dynamic_sampling: 'off'}\n"
    )
    out = tmp_path / "ddp"
    cmd = [
        sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
        "-m", "hiroc", "rl", "--suite", "spatial", "--config", str(preset),
        "--executor", str(runs / "subgoal"), "--planner", str(runs / "planner"), "--out", str(out),
    ]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "2 epochs on 2 rank(s)" in res.stdout
    rows = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [0, 1]
    assert rows[0]["rollout/groups_kept"] == 2  # one group per rank, both counted
    # SFT too; the closing line is rank 0's alone
    train = [*cmd[:8], "train", "executor", "--config", str(micro_preset), "--steps", "2",
             "--data", str(runs / "data"), "--out", str(tmp_path / "sft")]  # fmt: skip
    res = subprocess.run(train, capture_output=True, text=True, env=env, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.count("executor: 2 steps") == 1
