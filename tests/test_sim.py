"""The simulator's Python API: TaskEnv shapes, resets, determinism, state round trips, input
validation, physics robustness under random actions, the scripted expert and its CLI, and the
fixed init-state files."""

import json
import resource
import threading

import numpy as np
import pytest

import hiroc.sim.init_states as init_states_module
from hiroc import _core
from hiroc.cli import main
from hiroc.sim import (
    ScriptedExpert,
    StepInfo,
    TaskEnv,
    generate_init_states,
    load_init_states,
    run_expert_episode,
)
from hiroc.tasks import SUITES, TaskSpec, get_task
from hiroc.utils.io import atomic_write_npz

OBS_SHAPES = {
    "eef_pos": (3,),
    "eef_axis_angle": (3,),
    "gripper_qpos": (2,),
    "proprio": (8,),
    "joint_pos": (7,),
}


def random_actions(n, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (n, 7))


def rollout_states(world, actions):
    """The full state after each action: (len(actions), state_size)."""
    out = []
    for a in actions:
        world.step(a)
        out.append(world.get_state())
    return np.array(out)


@pytest.fixture(scope="module")
def world():
    return TaskEnv("spatial", 0)


# ---- API shapes -----------------------------------------------------------------------------
def test_observation_shapes_and_dtypes(world):
    obs = world.reset(init_state=0)
    assert set(obs) == {*OBS_SHAPES, "object_poses", "fixture_qpos"}
    for key, shape in OBS_SHAPES.items():
        assert obs[key].shape == shape and obs[key].dtype == np.float64, key
    n = len(world.object_names)
    assert n == len(world.spec.objects) + len(world.spec.fixtures) - 1  # less the table
    assert obs["object_poses"].shape == (n, 7) and obs["object_poses"].dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(obs["object_poses"][:, 3:], axis=1), 1, atol=1e-9)
    np.testing.assert_array_equal(
        obs["proprio"], np.concatenate([obs["eef_pos"], obs["eef_axis_angle"], obs["gripper_qpos"]])
    )
    # the hand starts above the table, pointing down (axis-angle near pi about a horizontal axis)
    assert obs["eef_pos"][2] > world.table_z + 0.1
    assert np.linalg.norm(obs["eef_axis_angle"]) > 2.5
    assert 0 <= obs["gripper_qpos"][0] <= 0.04 and -0.04 <= obs["gripper_qpos"][1] <= 0
    # the cabinet's three drawers and the stove knob, closed and off at init
    assert world.fixture_joint_names == (
        "wooden_cabinet_1/top_level",
        "wooden_cabinet_1/middle_level",
        "wooden_cabinet_1/bottom_level",
        "flat_stove_1/button",
    )
    assert obs["fixture_qpos"].shape == (4,) and obs["fixture_qpos"].dtype == np.float64
    np.testing.assert_allclose(obs["fixture_qpos"], 0, atol=0.006)


def test_fixture_qpos_follows_the_drawer():
    world = TaskEnv("goal", 0)  # open the middle drawer of the cabinet
    names = world.fixture_joint_names
    middle = names.index("wooden_cabinet_1/middle_level")
    expert = ScriptedExpert(world)
    obs = world.reset(init_state=0)
    start = obs["fixture_qpos"][middle]
    while True:
        action, _ = expert.act()
        obs, info = world.step(action)
        if info.done:
            break
    assert info.success and obs["fixture_qpos"][middle] < -0.14 < start


def test_properties(world):
    assert isinstance(world.spec, TaskSpec) and world.spec == get_task("spatial", 0)
    assert world.max_steps == 220
    assert world.num_init_states == 50
    assert world.robot_base.shape == (3,)
    assert world.state_size > world.init_state_size > 0
    assert "akita_black_bowl_1" in world.object_names


def test_step_info(world):
    world.reset(init_state=0)
    obs, info = world.step(np.zeros(7))
    assert isinstance(info, StepInfo)
    assert not (info.success or info.truncated or info.physics_error or info.done)
    assert info.subgoal_index == 0 and info.subgoal == world.spec.subgoals[0]
    assert info.subgoal_done_steps == [-1] * len(world.spec.plan)
    assert set(obs) == {*OBS_SHAPES, "object_poses", "fixture_qpos"}


def test_episode_is_truncated_at_the_step_limit():
    world = TaskEnv("spatial", 1)
    world.reset(init_state=0)
    hold = np.array([0, 0, 0, 0, 0, 0, -1.0])
    for step in range(1, world.max_steps + 1):
        _, info = world.step(hold)
        assert info.truncated == (step == world.max_steps), step
        assert world.episode_step == step
    assert not info.success and not info.physics_error


def test_a_finished_episode_refuses_another_step():
    world = TaskEnv("spatial", 1)
    world.reset(init_state=0)
    state = world.get_state()
    state[world.init_state_size] = world.max_steps - 1  # the tracker's episode step
    world.set_state(state)
    _, info = world.step(np.zeros(7))
    assert info.truncated
    with pytest.raises(RuntimeError, match=r"episode is over \(truncated at the step limit"):
        world.step(np.zeros(7))
    world.set_state(state)  # set_state (or reset) starts again
    world.step(np.zeros(7))


def test_set_state_checks_the_tracker_entries(world):
    world.reset(init_state=0)
    good = world.get_state()
    step = world.init_state_size  # the tracker: episode step, then subgoal completion steps
    for index, value, message in [
        (step, -3.0, "the episode step"),
        (step, 2.5, "the episode step"),
        (step + 1, 0.5, "a subgoal's completion step"),
        (step + 1, 7.0, "a subgoal's completion step"),  # after the episode step (0)
        (step + 1, -2.0, "a subgoal's completion step"),
    ]:
        bad = good.copy()
        bad[index] = value
        with pytest.raises(ValueError, match=f"entry {index} \\({message}"):
            world.set_state(bad)
    assert np.array_equal(world.get_state(), good)  # left as it was


# ---- resets and determinism -----------------------------------------------------------------
def test_reset_by_index_and_by_seed(world):
    a = world.reset(init_state=3)
    assert np.array_equal(world.get_state()[: world.init_state_size], world.init_state(3))
    b = world.reset(init_state=3)
    c = world.reset(init_state=4)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not np.array_equal(a["object_poses"], c["object_poses"])
    s1 = world.reset(seed=7)["object_poses"]
    s2 = world.reset(seed=7)["object_poses"]
    s3 = world.reset(seed=8)["object_poses"]
    assert np.array_equal(s1, s2) and not np.array_equal(s1, s3)
    # objects start resting on the table (origins within a few cm above it)
    movable = [world.object_names.index(o) for o, _ in world.spec.objects]
    z = s1[movable, 2]
    assert np.all(z > world.table_z - 0.01) and np.all(z < world.table_z + 0.15)


def test_same_init_state_and_actions_give_a_bit_identical_trajectory():
    actions = random_actions(60, seed=1)
    a, b = TaskEnv("goal", 5), TaskEnv("goal", 5)
    a.reset(init_state=2)
    b.reset(init_state=2)
    first = rollout_states(a, actions)
    assert np.array_equal(first, rollout_states(b, actions))
    a.reset(init_state=2)  # and the same world again
    assert np.array_equal(first, rollout_states(a, actions))
    assert not np.array_equal(first[0], first[-1])


def test_a_reset_state_does_not_depend_on_the_episode_before():
    """A seeded reset gives the same full state on a fresh world and on one whose expert has just
    grasped and let go (the weld's saved poses are part of the state)."""
    fresh, used = TaskEnv("object", 1), TaskEnv("object", 1)
    result = run_expert_episode(used, ScriptedExpert(used), 0)
    assert result.success  # the expert grasped the object and let it go
    fresh.reset(seed=7)
    used.reset(seed=7)
    assert np.array_equal(fresh.get_state(), used.get_state())


def test_get_set_state_round_trip_continues_identically():
    world = TaskEnv("long", 0)
    world.reset(init_state=1)
    rollout_states(world, random_actions(30, seed=2))
    saved = world.get_state()
    actions = random_actions(40, seed=3)
    after = rollout_states(world, actions)
    world.set_state(saved)
    assert np.array_equal(world.get_state(), saved)
    assert np.array_equal(rollout_states(world, actions), after)
    other = TaskEnv("long", 0)  # a state moves to a fresh TaskEnv of the same task
    other.set_state(saved)
    assert np.array_equal(rollout_states(other, actions), after)


def test_parallel_threads_match_a_sequential_run():
    # each TaskEnv steps in its own thread with the GIL released; ODE's generator is per thread
    tasks = [("spatial", 2), ("object", 4)]
    actions = random_actions(80, seed=4)

    def run(suite, task_id):
        world = TaskEnv(suite, task_id)
        world.reset(init_state=0)
        states = rollout_states(world, actions)
        expert = ScriptedExpert(world)
        return states, run_expert_episode(world, expert, init_state=1)

    sequential = [run(*t) for t in tasks]
    threaded = [None] * len(tasks)

    def worker(i):
        threaded[i] = run(*tasks[i])

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(len(tasks))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for (s_states, s_episode), (t_states, t_episode) in zip(sequential, threaded):
        assert np.array_equal(s_states, t_states)
        assert s_episode == t_episode


def test_memory_stays_flat_over_many_steps():
    world = TaskEnv("object", 2)

    def churn():
        for i in range(20):
            world.reset(init_state=i % 5)
            for a in random_actions(100, seed=i):
                world.step(a)
            world.get_state()

    churn()  # warm-up: allocators, caches
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    churn()
    churn()
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 10 * 1024  # KiB


# ---- bad input ------------------------------------------------------------------------------
def test_bad_actions_raise_and_leave_the_world_usable(world):
    world.reset(init_state=0)
    state = world.get_state()
    cases = [
        (np.zeros(6), r"shape \(7,\).*got \(6,\)"),
        (np.zeros((1, 7)), r"shape \(7,\).*got \(1, 7\)"),
        (np.zeros(7, dtype=complex), "real numbers.*float64.*complex128"),
        (np.array(["a"] * 7), "real numbers"),
        (np.array([0, 0, np.nan, 0, 0, 0, 0]), r"action\[2\] is nan.*finite"),
        (np.array([0, 0, 0, 0, 0, 0, np.inf]), r"action\[6\] is inf.*finite"),
    ]
    for action, message in cases:
        with pytest.raises(ValueError, match=message):
            world.step(action)
    assert np.array_equal(world.get_state(), state)  # nothing was stepped
    # float32 and lists are converted, and step exactly like float64
    _, info = world.step(np.zeros(7, np.float32))
    world.set_state(state)
    world.step([0.0] * 7)
    after_list = world.get_state()
    world.set_state(state)
    world.step(np.zeros(7))
    assert np.array_equal(world.get_state(), after_list) and not info.done


def test_unknown_suite_or_task_names_the_choices():
    with pytest.raises(ValueError, match="unknown suite 'kitchen'.*spatial, object, goal, long"):
        TaskEnv("kitchen", 0)
    with pytest.raises(ValueError, match="task_id 10 is out of range.*0..9"):
        TaskEnv("goal", 10)


@pytest.mark.parametrize("index", [50, -1])
def test_init_index_out_of_range(world, index):
    with pytest.raises(ValueError, match=f"init state {index} is out of range.*0..49"):
        world.reset(init_state=index)
    with pytest.raises(ValueError, match="must be an integer"):
        world.reset(init_state=1.5)
    assert world.reset(init_state=49)["eef_pos"].shape == (3,)  # still usable


def test_reset_arguments_and_state_checks(world):
    with pytest.raises(ValueError, match="exactly one of init_state"):
        world.reset()
    with pytest.raises(ValueError, match="exactly one of init_state"):
        world.reset(init_state=0, seed=1)
    with pytest.raises(ValueError, match=r"seed must be in \[0, 2\*\*64\)"):
        world.reset(seed=-1)
    with pytest.raises(ValueError, match="state must have shape"):
        world.set_state(np.zeros(5))
    with pytest.raises(ValueError, match="state must be float64"):
        world.set_state(np.zeros(world.state_size, np.float32))
    bad = world.get_state()
    bad[0] = np.nan
    with pytest.raises(ValueError, match=r"state\[0\] is NaN"):
        world.set_state(bad)
    with pytest.raises(RuntimeError, match="call reset"):
        TaskEnv("goal", 0).step(np.zeros(7))


def test_degenerate_inputs_raise_instead_of_crashing():
    world = TaskEnv("spatial", 0)
    world.reset(init_state=0)
    # a rotation too small to have an axis is no rotation
    _, info = world.step([0, 0, 0, 1e-320, 0, 0, 0])
    assert not info.physics_error
    header = _core.WORLD_STATE_HEADER
    good = world.get_state()
    cases = {
        "quaternion norm": (header + 3, 0.0),  # arm link 1's quaternion w, with x, y, z at ~0
        "grasped body": (header - 18, 6.0),  # a robot link cannot be welded to the hand
        "angular velocity": (header + 10, 1e160),
        "step counter": (0, 1e300),
    }
    for message, (index, value) in cases.items():
        bad = good.copy()
        if message == "quaternion norm":
            bad[index : index + 4] = 0.0
        else:
            bad[index] = value
        with pytest.raises(ValueError, match=message):
            world.set_state(bad)
    world.set_state(good)  # still usable
    _, info = world.step(np.zeros(7))
    assert not info.physics_error


def test_one_world_refuses_a_second_thread():
    world = TaskEnv("spatial", 0)
    world.reset(init_state=0)
    errors: list[Exception] = []

    def run() -> None:
        try:
            for _ in range(200):
                world.step(np.zeros(7))
        except RuntimeError as e:
            errors.append(e)

    threads = [threading.Thread(target=run) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors and "another thread" in str(errors[0])
    world.reset(init_state=0)  # and the world is fine afterwards
    world.step(np.zeros(7))


def test_physics_fault_truncates_and_the_world_resets():
    world = TaskEnv("object", 0)
    obs = world.reset(init_state=0)
    # the world state: a header, then per body pos 3, quat 4, linear velocity 3, ...; throw the
    # last object straight up at 19 m/s (a valid state) until it leaves the runaway box
    header, per_body = _core.WORLD_STATE_HEADER, _core.BODY_STATE_SIZE
    state = world.get_state()
    num_bodies = (world.init_state_size - header) // per_body
    state[header + per_body * (num_bodies - 1) + 9] = 19.0
    world.set_state(state)
    for _ in range(20):
        fault_obs, info = world.step(np.zeros(7))
        if info.done:
            break
    assert info.physics_error and info.truncated and info.done and not info.success
    assert all(np.all(np.isfinite(v)) for v in fault_obs.values())  # the last finite one
    with pytest.raises(RuntimeError, match="call reset"):
        world.step(np.zeros(7))
    again = world.reset(init_state=0)
    assert np.array_equal(again["object_poses"], obs["object_poses"])
    _, info = world.step(np.zeros(7))
    assert not info.physics_error


# ---- robustness under random actions --------------------------------------------------------
# the support boxes of task_env.cc's BuildScene, by table height: (centre xy, half extents xy)
TABLES = {
    0.9: ((0.0, 0.0), (0.5, 0.6)),
    0.437: ((-0.2425, 0.04), (0.5815, 0.861)),
    0.885: ((0.0, 0.0), (0.689, 1.393)),
    0.0: None,  # the floor scenes: the ground plane everywhere
}


@pytest.mark.slow
def test_random_actions_never_break_the_physics():
    """100k random steps over all four suites: no NaN, nothing tunnels through its support
    (more than 5 cm below it) or flies out of a 3 m box around the robot base; any physics fault
    comes back as truncated + physics_error and the world resets fine."""
    rng = np.random.default_rng(2024)
    total, per_task, faults = 100_000, 2_500, 0
    tasks = [(s, t) for s in SUITES for t in range(10)]  # every one of the 40 scenes
    assert len(tasks) * per_task == total
    for suite, task_id in tasks:
        world = TaskEnv(suite, task_id)
        table = TABLES[round(world.table_z, 3)]
        base = world.robot_base
        episode = 0
        world.reset(init_state=episode)
        action, hold = np.zeros(7), 0
        for step in range(per_task):
            # actions held for 1-10 steps sweep the arm through the scene (i.i.d. ones jitter)
            if hold == 0:
                action, hold = rng.uniform(-1, 1, 7), int(rng.integers(1, 11))
            hold -= 1
            obs, info = world.step(action)
            where = f"{suite} task {task_id} episode {episode} step {step}"
            for key, value in obs.items():
                assert np.all(np.isfinite(value)), f"{key} not finite, {where}"
            pos = obs["object_poses"][:, :3]
            far = np.abs(pos - base).max(axis=1)
            assert np.all(far < 1.5), f"{world.object_names[int(far.argmax())]} flew off, {where}"
            if table is None:
                support = np.zeros(len(pos))
            else:
                (cx, cy), (hx, hy) = table
                # over the table top (5 cm in from its edges) the support is the table
                over = (np.abs(pos[:, 0] - cx) < hx - 0.05) & (np.abs(pos[:, 1] - cy) < hy - 0.05)
                support = np.where(over, world.table_z, 0.0)
            sunk = support - pos[:, 2]
            assert np.all(sunk < 0.05), f"{world.object_names[int(sunk.argmax())]} sank, {where}"
            if info.physics_error:
                assert info.truncated
                faults += 1
            if info.done:
                episode = (episode + 1) % world.num_init_states
                world.reset(init_state=episode)
    assert faults <= total // 10_000, f"{faults} physics faults in {total} steps"


# ---- scripted expert ------------------------------------------------------------------------
def test_expert_python_loop_matches_the_cpp_episode_runner():
    world = TaskEnv("object", 1)
    expert = ScriptedExpert(world, action_noise=0.0)
    results = [run_expert_episode(world, expert, init_state=i) for i in range(3)]
    assert any(r.success for r in results), results
    for i, r in enumerate(results):
        world.reset(init_state=i)
        expert.reset()
        steps, subgoals = 0, []
        while True:
            action, subgoal = expert.act()
            assert action.shape == (7,) and action.dtype == np.float64
            subgoals.append(subgoal)
            _, info = world.step(action)
            steps += 1
            if info.done:
                break
        assert (info.success, steps, info.subgoal_done_steps) == (
            r.success,
            r.steps,
            r.subgoal_done_steps,
        )
        assert subgoals == sorted(subgoals)  # the plan runs in order
        if r.success:
            assert r.subgoals_completed == len(world.spec.plan)
            assert r.subgoal_done_steps == sorted(r.subgoal_done_steps)


@pytest.mark.parametrize("init_state", [5, 8, 20])
def test_expert_gives_up_a_waypoint_the_stretched_arm_cannot_reach(init_state):
    # spatial 6's far plate: the arm stops at its elbow limit short of the carry pose; the expert
    # moves on once the hand stands still instead of waiting out the waypoint
    world = TaskEnv("spatial", 6)
    result = run_expert_episode(world, ScriptedExpert(world), init_state=init_state)
    assert result.success, result


@pytest.mark.parametrize("init_state", [1, 23, 37])
def test_expert_approaches_again_after_a_grasp_that_holds_nothing(init_state):
    # long 1: the cream cheese boxed in by cartons; the first grasp lands on a neighbour
    world = TaskEnv("long", 1)
    result = run_expert_episode(world, ScriptedExpert(world), init_state=init_state)
    assert result.success, result


@pytest.mark.parametrize("init_state", [4, 12, 34])
def test_expert_pushes_a_drawer_out_to_its_limit_to_make_room(init_state):
    # long 3: the bottom drawer starts 14-15 cm out (LIBERO's Open range); the bowl (Ø 0.107)
    # fits between its front wall and the middle drawer's handle only at the 16 cm limit
    world = TaskEnv("long", 3)
    expert = ScriptedExpert(world)
    obs = world.reset(init_state=init_state)
    bottom = world.fixture_joint_names.index("white_cabinet_1/bottom_level")
    assert obs["fixture_qpos"][bottom] > -0.145
    expert.reset()
    out_most, place = 0.0, world.spec.subgoals.index("place the black bowl in the bottom drawer")
    while True:
        action, subgoal = expert.act()
        obs, info = world.step(action)
        if subgoal < place:
            out_most = min(out_most, obs["fixture_qpos"][bottom])
        if info.done:
            break
    assert out_most < -0.158
    assert info.success, info


def test_expert_noise_is_seeded():
    world = TaskEnv("object", 1)
    a = run_expert_episode(world, ScriptedExpert(world, 0.2, seed=1), init_state=0)
    b = run_expert_episode(world, ScriptedExpert(world, 0.2, seed=1), init_state=0)
    assert a == b
    with pytest.raises(ValueError, match="action_noise"):
        ScriptedExpert(world, action_noise=-1)
    with pytest.raises(ValueError, match="another TaskEnv"):
        run_expert_episode(TaskEnv("object", 1), ScriptedExpert(world), init_state=0)


def test_expert_cli_writes_json(tmp_path, capsys):
    path = tmp_path / "expert.json"
    assert (
        main(["expert", "--suite", "object", "--task", "1", "--trials", "2", "--json", str(path)])
        == 0
    )
    out = capsys.readouterr().out
    assert "pick up the cream cheese" in out and "/2" in out and "all" in out
    data = json.loads(path.read_text())
    task = data["tasks"][0]
    assert data["suite"] == "object" and task["task_id"] == 1 and task["trials"] == 2
    assert len(task["episodes"]) == 2 and task["successes"] == sum(
        e["success"] for e in task["episodes"]
    )
    assert data["total"]["trials"] == 2
    for e in task["episodes"]:
        assert len(e["subgoal_done_steps"]) == task["num_subgoals"] and e["steps"] > 0


@pytest.mark.parametrize(
    "args, message",
    [
        (["--suite", "kitchen"], "unknown suite 'kitchen'"),
        (["--suite", "goal", "--task", "10"], "task_id 10 is out of range"),
        (
            ["--suite", "goal", "--task", "0", "--trials", "51"],
            "trials must be an integer in 1..50",
        ),
    ],
)
def test_expert_cli_errors_exit_2(args, message, capsys):
    assert main(["expert", *args]) == 2
    assert message in capsys.readouterr().err


def test_cli_help_explains_the_new_commands(capsys):
    for argv in (["expert", "--help"], ["sim", "init-states", "--help"], ["--help"]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 0
    out = capsys.readouterr().out
    assert "scripted expert" in out and "init states" in out and "--trials" in out


# ---- fixed init states ----------------------------------------------------------------------
def test_init_states_cli_regenerates_the_shipped_states(tmp_path, capsys):
    """The command is deterministic and the shipped files are current (if this fails after a
    simulator change, run `hiroc sim init-states`)."""
    assert (
        main(["sim", "init-states", "--suite", "goal", "--num", "2", "--out", str(tmp_path)]) == 0
    )
    assert "goal.npz" in capsys.readouterr().out
    with np.load(tmp_path / "goal.npz") as f:
        fresh = {k: f[k] for k in f.files}
    assert int(fresh["format_version"]) == init_states_module.FORMAT_VERSION
    for t in range(10):
        states, seeds = generate_init_states("goal", t, num=2)
        assert np.array_equal(fresh[f"states_{t}"], states)
        assert np.array_equal(fresh[f"seeds_{t}"], seeds)
        shipped = load_init_states("goal", t)
        assert shipped.shape == (50, fresh["state_sizes"][t])
        assert np.array_equal(shipped[:2], states), (
            f"the shipped init states of goal task {t} are stale: run `hiroc sim init-states`"
        )
    assert not np.array_equal(fresh["states_0"][0], fresh["states_0"][1])


def _patched_dir(monkeypatch, tmp_path):
    monkeypatch.setattr(init_states_module, "INIT_STATES_DIR", tmp_path)
    return tmp_path / "spatial.npz"


def test_loader_rejects_a_missing_or_corrupt_file(monkeypatch, tmp_path):
    path = _patched_dir(monkeypatch, tmp_path)
    with pytest.raises(FileNotFoundError, match="hiroc sim init-states --suite spatial"):
        load_init_states("spatial", 0)
    path.write_bytes(b"not a zip archive at all")
    with pytest.raises(ValueError, match="not a readable init-state archive.*--suite spatial"):
        load_init_states("spatial", 0)
    with pytest.raises(ValueError, match="not a readable init-state archive"):
        TaskEnv("spatial", 0).reset(init_state=0)


def test_loader_rejects_a_truncated_file(monkeypatch, tmp_path):
    shipped = init_states_module.init_state_path("spatial").read_bytes()
    path = _patched_dir(monkeypatch, tmp_path)
    path.write_bytes(shipped[: len(shipped) // 2])
    with pytest.raises(ValueError, match="not a readable init-state archive.*--suite spatial"):
        load_init_states("spatial", 0)


def test_loader_rejects_a_state_size_the_simulator_no_longer_has(monkeypatch, tmp_path):
    with np.load(init_states_module.init_state_path("spatial")) as f:
        arrays = {k: f[k] for k in f.files}
    path = _patched_dir(monkeypatch, tmp_path)
    arrays["states_0"] = arrays["states_0"][:, :-1]
    arrays["state_sizes"] = arrays["state_sizes"] - 1
    atomic_write_npz(path, **arrays)
    size = TaskEnv("spatial", 0).init_state_size
    with pytest.raises(
        ValueError,
        match=f"{size - 1} values but the simulator's init state has {size}.*"
        "hiroc sim init-states --suite spatial",
    ):
        load_init_states("spatial", 0)
    arrays["format_version"] = np.int64(99)
    atomic_write_npz(path, **arrays)
    with pytest.raises(ValueError, match="format version 99"):
        load_init_states("spatial", 1)
