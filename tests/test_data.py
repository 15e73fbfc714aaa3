"""Expert demos in LIBERO's HDF5 layout: contents, replay, resuming, validation on read."""

import json

import h5py
import numpy as np
import pytest

from hiroc import ActionTokenizer
from hiroc.cli import main
from hiroc.data import (
    DatasetError,
    ExecutorDataset,
    generate,
    load_task_demos,
    query_steps,
    task_path,
)
from hiroc.data.planner_data import PlanSample, deduplicate
from hiroc.sim import TaskEnv

SIZE = 32  # small frames keep the test quick; the layout is the same at 128


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    report = generate("object", 2, out, task_ids=[1], camera_size=SIZE)
    return out, report


def test_generate_writes_libero_layout_with_subgoal_labels(dataset):
    out, report = dataset
    assert report.tasks[1]["demos"] == 2 and not report.tasks[1]["skipped"]
    path = task_path(out, "object", 1)
    assert path.parent.name == "libero_object" and path.name.endswith("_demo.hdf5")
    with h5py.File(path) as f:
        data = f["data"]
        assert data.attrs["num_demos"] == 2
        info = json.loads(data.attrs["problem_info"])
        assert info["language_instruction"] == TaskEnv("object", 1).spec.language
        demo = data["demo_0"]
        t = demo.attrs["num_samples"]
        assert data.attrs["total"] == t + data["demo_1"].attrs["num_samples"]
        shapes = {
            "actions": (t, 7),
            "robot_states": (t, 9),
            "rewards": (t,),
            "dones": (t,),
            "subgoal_index": (t,),
            "obs/agentview_rgb": (t, SIZE, SIZE, 3),
            "obs/eye_in_hand_rgb": (t, SIZE, SIZE, 3),
            "obs/gripper_states": (t, 2),
            "obs/joint_states": (t, 7),
            "obs/ee_states": (t, 6),
        }
        for key, shape in shapes.items():
            assert demo[key].shape == shape, key
        assert demo["rewards"][-1] == 1 and demo["rewards"][:-1].sum() == 0
    td = load_task_demos(path)
    plan = TaskEnv("object", 1).spec.subgoals
    assert td.subgoals == list(plan)
    for d in td.demos:
        index = d.subgoal_index
        assert index[0] == 0 and (np.diff(index) >= 0).all()  # the plan in order
        assert index[-1] == len(plan) - 1  # the last step completes the last subgoal
        assert d.agentview_rgb.std() > 5  # real frames


def test_demos_never_start_from_an_evaluation_state(dataset):
    """Demos come from seeded training init states: each demo's objects stand elsewhere than in
    every one of the 50 fixed (evaluation) init states, checked on the object poses."""
    out, _ = dataset
    world = TaskEnv("object", 1)
    fixed = [world.reset(init_state=i)["object_poses"][:, :3] for i in range(50)]
    for d in load_task_demos(task_path(out, "object", 1), images=False).demos:
        assert d.init_state_index == -1 and d.init_seed >= 0
        poses = world.set_state(d.init_state)["object_poses"][:, :3]
        # Object's placement regions are narrow (two fixed states can be 2.4 mm apart), so the
        # check is that no fixed state is this one: some object stands over a millimetre away
        nearest = min(np.abs(poses - f).max() for f in fixed)
        assert nearest > 1e-3


def test_demos_replay_in_the_simulator(dataset):
    out, _ = dataset
    demo = load_task_demos(task_path(out, "object", 1)).demos[1]
    world = TaskEnv("object", 1)
    world.set_state(demo.init_state)
    for t, action in enumerate(demo.actions):
        assert np.array_equal(world.get_state(), demo.states[t]), t
        _, info = world.step(action)
    assert info.success


class _Executed:
    """The world as record_demo sees it, keeping every command it executes."""

    def __init__(self, world):
        self.world, self.commands = world, []

    def step(self, action):
        self.commands.append(np.array(action))
        return self.world.step(action)

    def __getattr__(self, name):
        return getattr(self.world, name)


def test_dart_noise_disturbs_the_executed_commands_and_records_the_clean_ones():
    """With demo noise the env runs the expert's command plus noise drawn from the demo's seed,
    the file keeps the expert's own command, and the demo is the same for the same seed."""
    from hiroc.data import record_demo
    from hiroc.envs.pool import EnvPool
    from hiroc.sim import ScriptedExpert, perturbed

    pool = EnvPool("object", [1] * 2, camera_size=SIZE, autoreset="disabled")
    noise, seed = (0.15, 0.05), 7

    world = _Executed(TaskEnv("object", 1))
    expert = ScriptedExpert(world.world)

    def demo(noise):  # the commands the world executed for this demo alone
        world.commands = []
        return record_demo(world, expert, pool, seed=seed, noise=noise), world

    noisy, world = demo(noise)
    assert noisy is not None and len(world.commands) == noisy.num_samples
    rng = np.random.default_rng(seed)
    for clean, ran in zip(noisy.actions, world.commands):
        assert np.array_equal(ran, perturbed(clean, noise, rng))
        assert ran[6] == clean[6] and np.abs(ran).max() <= 1
    assert not np.allclose(np.array(world.commands)[:, :6], noisy.actions[:, :6])
    again, _ = demo(noise)
    assert np.array_equal(again.actions, noisy.actions)
    assert np.array_equal(again.states, noisy.states)
    still, world = demo((0.0, 0.0))  # the expert's own path, its commands run as recorded
    assert np.array_equal(np.array(world.commands), still.actions)
    n = min(still.num_samples, noisy.num_samples)
    assert not np.array_equal(still.states[:n], noisy.states[:n])


@pytest.mark.parametrize("bad", [(-0.1, 0.0), (float("nan"), 0.0), (0.1,), 0.1, (True, 0.0)])
def test_demo_noise_must_be_two_finite_stds(bad):
    from hiroc.config import RunConfig
    from hiroc.sim import check_demo_noise

    with pytest.raises(ValueError, match="two finite stds"):
        check_demo_noise(bad)
    with pytest.raises(ValueError, match="run: demo_noise"):
        RunConfig(demo_noise=bad)
    with pytest.raises(ValueError, match="two finite stds"):
        generate("object", 1, "unused", task_ids=[1], noise=bad)


def test_action_stats_are_written_beside_the_demos(dataset):
    out, _ = dataset
    stats = task_path(out, "object", 1).parent / "action_stats.json"
    tok = ActionTokenizer.load(stats)
    demo = load_task_demos(task_path(out, "object", 1), images=False).demos[0]
    assert tok.encode(demo.actions.astype(np.float32)).shape == demo.actions.shape


def test_a_complete_task_is_skipped_on_resume(dataset):
    out, _ = dataset
    path = task_path(out, "object", 1)
    before = path.stat().st_mtime_ns
    report = generate("object", 2, out, task_ids=[1], camera_size=SIZE)
    assert report.tasks[1]["skipped"] and path.stat().st_mtime_ns == before


def test_damaged_files_are_reported_by_name_and_key(dataset, tmp_path):
    out, _ = dataset
    good = task_path(out, "object", 1)
    truncated = tmp_path / "truncated_demo.hdf5"
    truncated.write_bytes(good.read_bytes()[:5000])
    with pytest.raises(DatasetError, match="truncated_demo.hdf5: damaged demo file"):
        load_task_demos(truncated)
    missing = tmp_path / "missing_key_demo.hdf5"
    missing.write_bytes(good.read_bytes())
    with h5py.File(missing, "a") as f:
        del f["data/demo_1/obs/ee_states"]
    with pytest.raises(DatasetError, match="missing_key_demo.hdf5.*data/demo_1/obs/ee_states"):
        load_task_demos(missing)
    with pytest.raises(DatasetError, match="no such demo file"):
        load_task_demos(tmp_path / "absent.hdf5")
    # a damaged task file is made again, not trusted
    damaged_out = tmp_path / "redo"
    path = task_path(damaged_out, "object", 1)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not hdf5")
    report = generate("object", 1, damaged_out, task_ids=[1], camera_size=SIZE)
    assert not report.tasks[1]["skipped"] and len(load_task_demos(path).demos) == 1


def _same_demos(a, b) -> bool:
    return len(a.demos) == len(b.demos) and all(
        np.array_equal(getattr(x, k), getattr(y, k))
        for x, y in zip(a.demos, b.demos)
        for k in ("actions", "states", "subgoal_index", "agentview_rgb", "eye_in_hand_rgb")
    )


def test_every_damaged_block_is_an_error_naming_the_file(dataset, tmp_path):
    """4096 random bytes over each of 40 places in a demo file: every read is a DatasetError
    naming the file, or, where the block hit bytes HDF5 does not use, the very same data."""
    out, _ = dataset
    good = task_path(out, "object", 1)
    data, ref = good.read_bytes(), load_task_demos(good)
    rng = np.random.default_rng(0)
    caught = 0
    for k, pos in enumerate(np.linspace(0, len(data) - 4096, 40).astype(int)):
        bad = bytearray(data)
        bad[pos : pos + 4096] = rng.bytes(4096)
        path = tmp_path / f"hit{k}_demo.hdf5"
        path.write_bytes(bytes(bad))
        try:
            got = load_task_demos(path)
        except DatasetError as e:
            assert str(path) in str(e)
            caught += 1
            continue
        assert _same_demos(got, ref), f"block at {pos} changed the data unnoticed"
    assert caught >= 30


def test_generate_remakes_a_damaged_file_and_refuses_other_settings(tmp_path, capsys):
    from hiroc.utils.settings import SettingsMismatch

    out = tmp_path / "demos"
    generate("object", 1, out, task_ids=[1], camera_size=SIZE)
    path = task_path(out, "object", 1)
    ref = load_task_demos(path)
    data = bytearray(path.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 4096] = bytes(4096)
    path.write_bytes(bytes(data))
    orphan = path.parent / f".{path.name}.tmp99999999"  # a killed run's, just before its rename
    orphan.write_bytes(b"half a file")
    report = generate("object", 1, out, task_ids=[1], camera_size=SIZE)
    assert not report.tasks[1]["skipped"] and "damaged" in report.tasks[1]["remade"]
    assert _same_demos(load_task_demos(path), ref)  # made again, the same
    assert not orphan.exists()
    with pytest.raises(SettingsMismatch, match=r"camera_size: 32 there, 64 now"):
        generate("object", 1, out, task_ids=[1], camera_size=2 * SIZE)
    with pytest.raises(SettingsMismatch, match=r"demos_per_task: 1 there, 2 now"):
        generate("object", 2, out, task_ids=[1], camera_size=SIZE)
    with pytest.raises(SettingsMismatch, match=r"demo_noise: \[0.0, 0.0\] there, \[0.1, 0.0\] now"):
        generate("object", 1, out, task_ids=[1], camera_size=SIZE, noise=(0.1, 0))
    argv = ["data", "generate", "--suite", "object", "--task", "1", "--demos-per-task", "1",
            "--out", str(out), "--size", "64"]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "camera_size: 32 there, 64 now" in err and str(path) in err


def test_training_reports_a_damaged_file_in_one_line(dataset, tmp_path, capsys):
    out, _ = dataset
    data = tmp_path / "data"
    (data / "libero_object").mkdir(parents=True)
    good = task_path(out, "object", 1)
    damaged = bytearray(good.read_bytes())
    damaged[len(damaged) // 2 : len(damaged) // 2 + 4096] = bytes(4096)
    bad = data / "libero_object" / good.name
    bad.write_bytes(bytes(damaged))
    (bad.parent / "action_stats.json").write_bytes((good.parent / "action_stats.json").read_bytes())
    for model in ("executor", "planner"):
        argv = ["train", model, "--data", str(data), "--out", str(tmp_path / model), "--steps", "1"]
        assert main(argv) == 2
        err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
        assert len(err) == 1 and str(bad) in err[0] and "damaged" in err[0]


def test_files_of_two_frame_sizes_are_not_mixed(dataset, tmp_path):
    from hiroc.data import load_demo_set, write_task_demos

    out, _ = dataset
    first = task_path(out, "object", 1)
    other = write_task_demos(  # as a --size 64 run would record it
        tmp_path / "other_demo.hdf5", "object", 2, load_task_demos(first).demos, 2 * SIZE
    )
    files = [first, other]
    with pytest.raises(DatasetError, match="64 px frames.*32 px"):
        load_demo_set(files)
    with pytest.raises(DatasetError, match="64 px frames"):
        ExecutorDataset(files)


def test_cli_generate_and_errors(tmp_path, capsys):
    assert (
        main(
            [
                "data",
                "generate",
                "--suite",
                "object",
                "--task",
                "1",
                "--demos-per-task",
                "1",
                "--out",
                str(tmp_path),
                "--size",
                str(SIZE),
                "--noise",
                "0.1",
                "0.05",
            ]
        )
        == 0
    )
    assert "1 demos" in capsys.readouterr().out
    with h5py.File(task_path(tmp_path, "object", 1)) as f:
        assert json.loads(f["data"].attrs["env_args"])["demo_noise"] == [0.1, 0.05]
    argv = [
        "data",
        "generate",
        "--suite",
        "object",
        "--out",
        str(tmp_path / "b"),
        "--noise",
        "-1",
        "0",
    ]
    assert main(argv) == 2
    assert "two finite stds" in capsys.readouterr().err
    assert main(["data", "generate", "--suite", "nope", "--out", str(tmp_path)]) == 2
    assert "nope" in capsys.readouterr().err
    assert (
        main(
            [
                "data",
                "generate",
                "--suite",
                "object",
                "--demos-per-task",
                "0",
                "--out",
                str(tmp_path),
            ]
        )
        == 2
    )


def test_planner_dataset_in_llamafactory_format(dataset, tmp_path):
    out, _ = dataset
    assert main(["data", "plan", "--demos", str(out), "--out", str(tmp_path)]) == 0
    info = json.loads((tmp_path / "dataset_info.json").read_text())
    assert info["hiroc_plan"]["formatting"] == "sharegpt"
    records = json.loads((tmp_path / "plan.json").read_text())
    plan = TaskEnv("object", 1).spec.subgoals
    labels = {r["messages"][1]["content"] for r in records}
    assert labels == set(plan)  # every subgoal boundary is a query step
    for r in records:
        user, assistant = r["messages"]
        assert (user["role"], assistant["role"]) == ("user", "assistant")
        assert user["content"].count("<image>") == len(r["images"]) == 2  # agentview, wrist
        for name in r["images"]:
            assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        k = plan.index(assistant["content"])
        # the previous query's answer: this subgoal mid-segment, the one before at a boundary
        previous = {plan[k - 1] if k else "none", plan[k]}
        assert any(f"Previous subgoal: {p}." in user["content"] for p in previous)


def test_query_steps_follow_the_cadence_and_the_boundaries():
    index = np.array([0] * 170 + [1] * 5 + [2] * 200)
    assert query_steps(index, replan_every=20) == [0, 160, 170, 175, 320]


def test_deduplicate_drops_duplicates_and_ambiguous_samples():
    img = np.zeros((4, 4, 3), np.uint8)
    other = np.ones((4, 4, 3), np.uint8)
    samples = [
        PlanSample(img, "p", "a", "e0"),
        PlanSample(img, "p", "a", "e1"),  # duplicate
        PlanSample(other, "p", "a", "e0"),
        PlanSample(other, "p", "b", "e1"),  # same frame and prompt, other label: ambiguous
    ]
    kept, duplicates, ambiguous = deduplicate(samples)
    assert [s.episode for s in kept] == ["e0"] and duplicates == 1 and ambiguous == 2


def test_executor_dataset_chunks_and_masks(dataset):
    out, _ = dataset
    files = [task_path(out, "object", 1)]
    subgoal = ExecutorDataset(files, "subgoal")
    flat = ExecutorDataset(files, "instruction")
    demo = load_task_demos(files[0]).demos[0]
    assert len(subgoal) == len(flat) == sum(d.num_samples for d in subgoal.tasks[0].demos)
    plan = subgoal.tasks[0].subgoals
    first = subgoal[0]
    assert first["text"] == plan[0] and flat[0]["text"] == subgoal.tasks[0].language
    assert first["actions"].shape == (8, 7) and first["mask"].all()
    assert np.allclose(first["actions"], demo.actions[:8])
    assert first["agentview"].shape == (SIZE, SIZE, 3) and first["proprio"].shape == (8,)
    # a chunk starting just before a subgoal boundary runs on under its first step's subgoal:
    # in the loop all of a call's actions run under that call's text
    boundary = int(np.nonzero(np.diff(demo.subgoal_index))[0][0]) + 1
    s, f = subgoal[boundary - 3], flat[boundary - 3]
    assert s["mask"].all() and f["mask"].all() and s["text"] == plan[0]
    assert np.allclose(s["actions"], demo.actions[boundary - 3 : boundary + 5])
    assert subgoal[boundary]["text"] == plan[1]
    # the episode's last step: one action, the rest padded with zeros
    last = subgoal[demo.num_samples - 1]
    assert last["mask"].tolist() == [True] + [False] * 7 and (last["actions"][1:] == 0).all()
    # a batch is the same samples stacked, texts by index
    b = subgoal.batch([0, boundary, demo.num_samples - 1])
    assert b["agentview"].shape == (3, SIZE, SIZE, 3) and b["actions"].shape == (3, 8, 7)
    assert [subgoal.texts[i] for i in b["text_index"]] == [plan[0], plan[1], last["text"]]
    assert np.array_equal(b["mask"][2], last["mask"])
    with pytest.raises(IndexError):
        subgoal[len(subgoal)]
    with pytest.raises(IndexError, match="out of range"):
        subgoal.batch([0, -1])


def test_a_text_shift_takes_the_text_of_another_step_of_the_same_demo(dataset):
    out, _ = dataset
    subgoal = ExecutorDataset([task_path(out, "object", 1)], "subgoal")
    demos = subgoal.tasks[0].demos
    plan = subgoal.tasks[0].subgoals
    boundary = int(np.nonzero(np.diff(demos[0].subgoal_index))[0][0]) + 1
    second = demos[0].num_samples  # the second demo's first sample
    idx = [boundary, boundary - 1, boundary, 0, second]
    b = subgoal.batch(idx, text_shift=[-1, 1, 0, -5, -1])
    # the step before the boundary has the first subgoal, the one after it the second; a shift
    # is clipped to its own demo, never reaching into the demo before it
    assert [subgoal.texts[i] for i in b["text_index"]] == [
        plan[0],
        plan[1],
        plan[1],
        plan[0],
        plan[0],
    ]
    # the frames and actions stay the sample's own
    plain = subgoal.batch(idx)
    assert all(np.array_equal(b[k], plain[k]) for k in ("agentview", "actions", "mask"))
