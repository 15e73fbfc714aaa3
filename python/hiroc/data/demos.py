"""Expert demonstrations in LIBERO's HDF5 layout (robomimic style), plus HiRoC's subgoal labels.

    hiroc data generate --suite spatial --demos-per-task 50 --out data/

writes, per task, `DIR/libero_<suite>/<bddl name>_demo.hdf5`:

    data   attrs: env_name, problem_info (JSON: problem_name, language_instruction), env_args
           (JSON), num_demos, total, subgoals (JSON list: the plan), image_convention
           ("upright": row 0 is the top; LIBERO's frames are flipped)
    data/demo_<i>/actions        (T, 7) float64    the expert's actions
    data/demo_<i>/states         (T, S) float64    full sim state before each action
    data/demo_<i>/robot_states   (T, 9) float64    fingers, eef position, eef quaternion (xyzw)
    data/demo_<i>/rewards        (T,) uint8        1 on the last (successful) step
    data/demo_<i>/dones          (T,) uint8        likewise
    data/demo_<i>/subgoal_index  (T,) int32        the tracker's current plan subgoal at each step
    data/demo_<i>/obs/agentview_rgb    (T, H, W, 3) uint8
    data/demo_<i>/obs/eye_in_hand_rgb  (T, H, W, 3) uint8
    data/demo_<i>/obs/gripper_states   (T, 2)  float64
    data/demo_<i>/obs/joint_states     (T, 7)  float64
    data/demo_<i>/obs/ee_states        (T, 6)  float64  eef position and axis-angle
    demo attrs: num_samples, init_state (S,) the full state at step 0, init_state_index (-1 for a
                freshly sampled one), init_seed (its sampler seed), success
    root attr:  hiroc_sha256, the digest of every attribute, every dataset's name, dtype and
                shape, and the bytes of every dataset but the frames

Every dataset carries HDF5's fletcher32 checksum, checked on each read; with the digest, a damaged
file is a DatasetError naming it, never different data. `env_args` records the settings the file
was made with (camera_size, demos_per_task, demo_noise): a rerun that asks for others is refused.

`demo_noise` (position std, rotation std; default none) is DART's disturbance (Laskey et al.,
"DART: Noise Injection for Robust Imitation Learning", CoRL 2017): Gaussian noise is added to the
translation and rotation commands the env executes while the expert's clean command is recorded,
so the demos visit states off the expert's own path and label them with its correction.

Only successful episodes are kept. The expert runs from fresh init states drawn from the task's
init distribution (`hiroc.sim.training_seed(..., "demos")`, attempt 0, 1, ...), never from the 50
fixed init states, which are the evaluation states, until the task has its demos. Each task file is
written under a temporary name, fsynced and renamed, so a killed run leaves whole files only and
resumes where it stopped; a rerun remakes a damaged file and removes a killed run's temporary
files. `action_stats.json` beside the files holds the suite's OpenVLA action statistics
(q01/q99)."""

from __future__ import annotations

# h5py loads where a file is read or written (start-up of the commands that need none).
import hashlib
import json
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hiroc import __version__
from hiroc.envs.pool import EnvPool
from hiroc.sim import NO_NOISE, ScriptedExpert, TaskEnv, check_demo_noise, perturbed, training_seed
from hiroc.tasks import get_task, normalize_suite
from hiroc.tokenizer import ActionTokenizer
from hiroc.utils.io import lock_folder, write_file_atomically
from hiroc.utils.settings import check_settings

RENDER_BATCH = 16  # states rendered per call
MAX_ATTEMPTS_FACTOR = 3  # give up on a task after this many episodes per wanted demo
GIVE_UP_AFTER = 10  # ... or after this many without a single success


class DatasetError(ValueError):
    """A demo file is missing, damaged or inconsistent; the message names the file (and key)."""


@dataclass
class Demo:
    actions: np.ndarray  # (T, 7)
    states: np.ndarray  # (T, S)
    subgoal_index: np.ndarray  # (T,) int32
    agentview_rgb: np.ndarray  # (T, H, W, 3) uint8
    eye_in_hand_rgb: np.ndarray  # (T, H, W, 3) uint8
    gripper_states: np.ndarray  # (T, 2)
    joint_states: np.ndarray  # (T, 7)
    ee_states: np.ndarray  # (T, 6)
    init_state: np.ndarray  # (S,) full state at step 0
    init_state_index: int
    success: bool = True
    init_seed: int = -1  # the sampler seed of a freshly drawn init state (-1: a fixed one)
    rewards: np.ndarray = field(default=None)  # (T,) uint8
    dones: np.ndarray = field(default=None)

    def __post_init__(self) -> None:
        n = len(self.actions)
        if self.rewards is None:
            self.rewards = np.zeros(n, np.uint8)
            self.rewards[-1] = int(self.success)
        if self.dones is None:
            self.dones = self.rewards.copy()

    @property
    def num_samples(self) -> int:
        return len(self.actions)

    @property
    def robot_states(self) -> np.ndarray:
        return np.concatenate(
            [self.gripper_states, self.ee_states[:, :3], _quat_xyzw(self.ee_states[:, 3:])], 1
        )


@dataclass
class TaskDemos:
    """The demos of one task file and its metadata."""

    path: Path
    suite: str
    task_id: int
    language: str
    subgoals: list[str]
    demos: list[Demo]
    settings: dict = field(default_factory=dict)  # what it was made with (env_args)
    digest: str = ""  # the file's content digest (hiroc_sha256)

    @property
    def camera_size(self) -> int:
        return int(self.settings["camera_size"])


def _quat_xyzw(axis_angle: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(axis_angle, axis=1, keepdims=True)
    axis = np.divide(axis_angle, angle, out=np.zeros_like(axis_angle), where=angle > 0)
    return np.concatenate([axis * np.sin(angle / 2), np.cos(angle / 2)], 1)


def suite_folder(out_dir: str | os.PathLike, suite: str) -> Path:
    """Where a suite's task files and action statistics go (LIBERO's folder names)."""
    suite = normalize_suite(suite)
    return Path(out_dir) / ("libero_10" if suite == "long" else f"libero_{suite}")


def task_path(out_dir: str | os.PathLike, suite: str, task_id: int) -> Path:
    spec = get_task(suite, task_id)
    return suite_folder(out_dir, spec.suite) / f"{spec.name}_demo.hdf5"


# ---- recording ---------------------------------------------------------------------------------
def record_demo(
    world: TaskEnv,
    expert: ScriptedExpert,
    pool: EnvPool,
    init_state: int | None = None,
    seed: int | None = None,
    noise: tuple[float, float] = NO_NOISE,
) -> Demo | None:
    """One expert episode from fixed init state `init_state` (or one sampled from `seed`),
    rendered with `pool` (envs of the same task); None if the expert did not succeed. With
    `noise` (position, rotation stds), the env executes DART-perturbed commands, drawn from the
    same seed, and the expert's clean ones are recorded."""
    obs = world.reset(init_state=init_state, seed=seed)
    index = -1 if init_state is None else int(init_state)
    rng = np.random.default_rng(index if seed is None else seed)
    disturb = any(noise)
    expert.reset()
    states, actions, subgoals, proprio, joints = [], [], [], [], []
    current = 0
    while True:
        states.append(world.get_state())
        proprio.append(obs["proprio"])
        joints.append(obs["joint_pos"])
        subgoals.append(current)
        action, _ = expert.act()
        actions.append(action)
        obs, info = world.step(perturbed(action, noise, rng) if disturb else action)
        current = info.subgoal_index
        if info.done:
            break
    if not info.success:
        return None
    frames = render_states(pool, states)
    proprio = np.asarray(proprio)
    return Demo(
        actions=np.asarray(actions),
        states=np.asarray(states),
        subgoal_index=np.asarray(subgoals, np.int32),
        agentview_rgb=frames["agentview_image"],
        eye_in_hand_rgb=frames["eye_in_hand_image"],
        gripper_states=proprio[:, 6:8],
        joint_states=np.asarray(joints),
        ee_states=proprio[:, :6],
        init_state=states[0],
        init_state_index=index,
        init_seed=-1 if seed is None else int(seed),
    )


def render_states(pool: EnvPool, states: list[np.ndarray]) -> dict[str, np.ndarray]:
    """Both camera images of each full state, rendered `pool.num_envs` at a time."""
    out: dict[str, list[np.ndarray]] = {"agentview_image": [], "eye_in_hand_image": []}
    for first in range(0, len(states), pool.num_envs):
        chunk = states[first : first + pool.num_envs]
        for i, s in enumerate(chunk):
            pool.set_state(i, s)
        obs, _ = pool.observe()
        for key in out:
            out[key].append(obs[key][: len(chunk)].copy())
    return {k: np.concatenate(v) for k, v in out.items()}


# ---- files ---------------------------------------------------------------------------------------
def write_task_demos(
    path: str | os.PathLike,
    suite: str,
    task_id: int,
    demos: list[Demo],
    camera_size: int,
    demos_per_task: int | None = None,
    noise: tuple[float, float] = NO_NOISE,
) -> Path:
    """Writes one task's demos atomically: a temporary name, every dataset checksummed
    (fletcher32), the content digest, fsync, then the rename. `demos_per_task` (default: as
    many as given) is the count asked for and `noise` the DART noise they were recorded with,
    which a rerun compares."""
    import h5py

    spec = get_task(suite, task_id)
    checked = {"fletcher32": True}

    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as f:
            data = f.create_group("data")
            data.attrs["env_name"] = f"hiroc/LIBERO-{spec.suite.capitalize()}-v0"
            data.attrs["problem_info"] = json.dumps(
                {"problem_name": spec.name, "language_instruction": spec.language}
            )
            data.attrs["env_args"] = json.dumps(
                {
                    "suite": spec.suite,
                    "task_id": task_id,
                    "camera_size": camera_size,
                    "demos_per_task": len(demos) if demos_per_task is None else demos_per_task,
                    "demo_noise": list(noise),
                    "hiroc_version": __version__,
                }
            )
            data.attrs["num_demos"] = len(demos)
            data.attrs["total"] = int(sum(d.num_samples for d in demos))
            data.attrs["subgoals"] = json.dumps(list(spec.subgoals))
            data.attrs["image_convention"] = "upright"
            for i, d in enumerate(demos):
                g = data.create_group(f"demo_{i}")
                for key in ("actions", "states", "robot_states", "rewards", "dones"):
                    g.create_dataset(key, data=getattr(d, key), **checked)
                g.create_dataset("subgoal_index", data=d.subgoal_index, **checked)
                o = g.create_group("obs")
                for key in _IMAGE_KEYS:
                    o.create_dataset(key, data=getattr(d, key), compression="lzf", **checked)
                for key in ("gripper_states", "joint_states", "ee_states"):
                    o.create_dataset(key, data=getattr(d, key), **checked)
                g.attrs["num_samples"] = d.num_samples
                g.attrs["init_state"] = d.init_state
                g.attrs["init_state_index"] = d.init_state_index
                g.attrs["init_seed"] = d.init_seed
                g.attrs["success"] = d.success
        # the digest of what reads back, so that a reader computes the very same
        with h5py.File(tmp, "r+") as f:
            f.attrs[_DIGEST] = content_digest(f)

    return write_file_atomically(path, write)


_DIGEST = "hiroc_sha256"
_IMAGE_KEYS = ("agentview_rgb", "eye_in_hand_rgb")  # checked by fletcher32 alone (read in bulk)


def content_digest(f) -> str:
    """SHA-256 over an open HDF5 file's attributes (but the digest's own), every dataset's name,
    dtype and shape, and every dataset's bytes except the camera frames'."""
    import h5py

    h = hashlib.sha256()

    def attrs(obj) -> None:
        for key in sorted(obj.attrs):
            if obj.name == "/" and key == _DIGEST:
                continue
            value = np.asarray(obj.attrs[key])
            h.update(f"@{key}:{value.dtype.str}:{value.shape}:".encode())
            h.update(value.tobytes() if value.dtype.kind != "O" else str(value).encode())

    def visit(obj) -> None:
        h.update(f"<{obj.name}>".encode())
        attrs(obj)
        if isinstance(obj, h5py.Dataset):
            h.update(f"{obj.dtype.str}:{obj.shape}".encode())
            if obj.name.rsplit("/", 1)[-1] not in _IMAGE_KEYS:
                h.update(np.ascontiguousarray(obj[()]).tobytes())
            return
        for key in sorted(obj):
            visit(obj[key])

    visit(f)
    return h.hexdigest()


_DEMO_KEYS = (
    "actions",
    "states",
    "robot_states",
    "rewards",
    "dones",
    "subgoal_index",
    "obs/agentview_rgb",
    "obs/eye_in_hand_rgb",
    "obs/gripper_states",
    "obs/joint_states",
    "obs/ee_states",
)


def load_task_demos(
    path: str | os.PathLike, images: bool = True, verify_images: bool = False
) -> TaskDemos:
    """Reads and validates one task file. A missing or damaged file (a checksum or the digest
    fails, a key or attribute is missing, lengths disagree, HDF5 cannot parse it) raises
    DatasetError naming the file. The frames are checked as they are read; with images=False,
    `verify_images` reads them through once (to check them) without keeping them."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such demo file")
    try:
        with h5py.File(path, "r") as f:
            return _read_task(f, path, images, verify_images)
    except DatasetError:
        raise
    # a damaged file fails in whatever way HDF5 and h5py meet the damage (OSError for a bad
    # checksum or header, KeyError for a lost link, ValueError or TypeError for a garbled type,
    # RuntimeError, ...): every one of them means the file is damaged
    except Exception as e:
        raise DatasetError(
            f"{path}: damaged demo file ({type(e).__name__}: {e}); remove it, or rerun "
            "'hiroc data generate', which makes it again"
        ) from e


def _read_task(f, path: Path, images: bool, verify_images: bool) -> TaskDemos:
    if "data" not in f:
        raise DatasetError(f"{path}: missing key 'data'")
    data = f["data"]
    for key in ("problem_info", "env_args", "subgoals", "num_demos"):
        if key not in data.attrs:
            raise DatasetError(f"{path}: missing attribute data.{key}")
    info = json.loads(data.attrs["problem_info"])
    args = json.loads(data.attrs["env_args"])
    subgoals = json.loads(data.attrs["subgoals"])
    num = int(data.attrs["num_demos"])
    demos = []
    for i in range(num):
        name = f"demo_{i}"
        if name not in data:
            raise DatasetError(f"{path}: missing key 'data/{name}' (num_demos is {num})")
        g = data[name]
        arrays = {}
        for key in _DEMO_KEYS:
            if key not in g:
                raise DatasetError(f"{path}: missing key 'data/{name}/{key}'")
            if images or not key.endswith("_rgb"):
                arrays[key] = g[key][()]
            elif verify_images:
                for chunk in g[key].iter_chunks():
                    g[key][chunk]
        lengths = {k: len(v) for k, v in arrays.items()}
        if len(set(lengths.values())) != 1:
            raise DatasetError(f"{path}: data/{name} has unequal lengths {lengths}")
        empty = np.zeros((len(arrays["actions"]), 0, 0, 3), np.uint8)
        demos.append(
            Demo(
                actions=arrays["actions"],
                states=arrays["states"],
                subgoal_index=arrays["subgoal_index"],
                agentview_rgb=arrays.get("obs/agentview_rgb", empty),
                eye_in_hand_rgb=arrays.get("obs/eye_in_hand_rgb", empty),
                gripper_states=arrays["obs/gripper_states"],
                joint_states=arrays["obs/joint_states"],
                ee_states=arrays["obs/ee_states"],
                init_state=np.asarray(g.attrs["init_state"]),
                init_state_index=int(g.attrs["init_state_index"]),
                init_seed=int(g.attrs.get("init_seed", -1)),
                success=bool(g.attrs["success"]),
                rewards=arrays["rewards"],
                dones=arrays["dones"],
            )
        )
    # last, so that a missing key is named as such first
    if _DIGEST not in f.attrs:
        raise DatasetError(
            f"{path}: has no content digest (written by an older hiroc); make it again"
        )
    if f.attrs[_DIGEST] != content_digest(f):
        raise DatasetError(f"{path}: its content does not match its digest (damaged)")
    return TaskDemos(
        path,
        args["suite"],
        int(args["task_id"]),
        info["language_instruction"],
        subgoals,
        demos,
        args,
        str(f.attrs[_DIGEST]),
    )


def load_demo_set(files: Iterable[str | os.PathLike], images: bool = True) -> list[TaskDemos]:
    """The task files one model trains on, read and checked to be one dataset: a file whose
    frames have another size than the first one's is a DatasetError naming both."""
    tasks = [load_task_demos(f, images) for f in files]
    for t in tasks[1:]:
        if t.camera_size != tasks[0].camera_size:
            raise DatasetError(
                f"{t.path} has {t.camera_size} px frames, {tasks[0].path} {tasks[0].camera_size} "
                "px: the files come from two 'hiroc data generate --size' runs"
            )
    return tasks


def data_digest(tasks: Iterable[TaskDemos]) -> str:
    """One digest of a set of task files' contents (what a checkpoint records of its data)."""
    h = hashlib.sha256()
    for t in sorted(tasks, key=lambda t: t.path.name):
        h.update(f"{t.path.name}:{t.digest};".encode())
    return h.hexdigest()


# ---- the command ---------------------------------------------------------------------------------
@dataclass
class GenerateReport:
    suite: str
    # task id -> {"demos", "attempts", "seconds", "skipped", "remade": why the file was made
    # again (it was damaged), or None}
    tasks: dict[int, dict]
    seconds: float

    @property
    def demos(self) -> int:
        return sum(t["demos"] for t in self.tasks.values())


def generate(
    suite: str,
    demos_per_task: int,
    out_dir: str | os.PathLike,
    task_ids: Iterable[int] | None = None,
    camera_size: int = 128,
    progress: Callable[[int], None] | None = None,
    noise: tuple[float, float] = NO_NOISE,
) -> GenerateReport:
    """Expert demos for every task of `suite` (or `task_ids`), skipping tasks whose file is
    already complete and made with these settings; a damaged file is made again, and a file made
    with another camera_size or demos_per_task is refused (SettingsMismatch) before any work.
    Then the suite's action statistics. A task may end with fewer demos than asked (the report's
    "demos" and "attempts" say so; none: no file). `progress(k)` is told of k new demos. The
    suite's folder is locked meanwhile (a second writer is refused). `noise`: the DART noise
    (position, rotation stds) of `record_demo`."""
    suite = normalize_suite(suite)
    if isinstance(demos_per_task, bool) or not isinstance(demos_per_task, (int, np.integer)):
        raise TypeError(f"demos_per_task must be an integer, got {demos_per_task!r}")
    if demos_per_task < 1:
        raise ValueError(f"--demos-per-task must be >= 1, got {demos_per_task}")
    ids = list(range(10)) if task_ids is None else [int(t) for t in task_ids]
    noise = check_demo_noise(noise)
    settings = {
        "camera_size": int(camera_size),
        "demos_per_task": int(demos_per_task),
        "demo_noise": list(noise),
    }
    start = time.perf_counter()
    with lock_folder(suite_folder(out_dir, suite)):  # also removes a killed run's temp files
        kept: dict[int, TaskDemos] = {}
        damaged: dict[int, str] = {}
        for task_id in ids:  # every existing file is checked before any work
            path = task_path(out_dir, suite, task_id)
            if not path.is_file():
                continue
            try:
                done = load_task_demos(path, images=False, verify_images=True)
            except DatasetError as e:
                damaged[task_id] = str(e)
                continue
            made = {"demo_noise": list(NO_NOISE), **done.settings}
            check_settings(
                {k: made[k] for k in settings if k in made},
                settings,
                str(path),
                "use another --out, or remove the file to make it with these settings",
            )
            kept[task_id] = done
        report = {
            t: {"demos": len(d.demos), "attempts": 0, "seconds": 0.0, "skipped": True}
            for t, d in kept.items()
        }
        if progress and kept:
            progress(demos_per_task * len(kept))
        for task_id in ids:
            if task_id not in kept:
                report[task_id] = _generate_task(
                    suite, task_id, demos_per_task, out_dir, camera_size, progress, noise
                )
            report[task_id]["remade"] = damaged.get(task_id)
        if any(r["demos"] for r in report.values()):
            write_action_stats(out_dir, suite)
    return GenerateReport(suite, {t: report[t] for t in ids}, time.perf_counter() - start)


def _generate_task(
    suite: str,
    task_id: int,
    demos_per_task: int,
    out_dir: str | os.PathLike,
    camera_size: int,
    progress: Callable[[int], None] | None,
    noise: tuple[float, float],
) -> dict:
    t0 = time.perf_counter()
    world = TaskEnv(suite, task_id)
    expert = ScriptedExpert(world)
    pool = EnvPool(suite, [task_id] * RENDER_BATCH, camera_size=camera_size, autoreset="disabled")
    demos: list[Demo] = []
    attempts = 0
    while len(demos) < demos_per_task and attempts < MAX_ATTEMPTS_FACTOR * demos_per_task:
        if attempts >= GIVE_UP_AFTER and not demos:
            break
        seed = training_seed(suite, task_id, attempts, "demos")
        demo = record_demo(world, expert, pool, seed=seed, noise=noise)
        attempts += 1
        if demo is not None:
            demos.append(demo)
            if progress:
                progress(1)
    path = task_path(out_dir, suite, task_id)
    if demos:  # a task the expert cannot solve gets no file (the report says so)
        write_task_demos(path, suite, task_id, demos, camera_size, demos_per_task, noise)
    else:
        path.unlink(missing_ok=True)  # a damaged one
    return {
        "demos": len(demos),
        "attempts": attempts,
        "seconds": time.perf_counter() - t0,
        "skipped": False,
    }


def write_action_stats(out_dir: str | os.PathLike, suite: str) -> Path:
    """The suite's action statistics (OpenVLA q01/q99, computed in C++) over every demo file."""
    suite = normalize_suite(suite)
    folder = suite_folder(out_dir, suite)
    actions = [
        d.actions
        for path in sorted(folder.glob("*_demo.hdf5"))
        for d in load_task_demos(path, images=False).demos
    ]
    if not actions:
        raise DatasetError(f"{folder}: no demo files to compute action statistics from")
    tok = ActionTokenizer.from_actions(np.concatenate(actions).astype(np.float32))
    return tok.save(folder / "action_stats.json", name=folder.name)
