"""The fixed init states: 50 settled scenes per task, where every evaluation episode starts.

Each state comes from the C++ `TaskEnv::SampleInitState(seed)` (objects rejection-sampled in their
BDDL regions, one second of settling, the arm at LIBERO's init pose) with a seed derived from
(base seed, suite, task, index), so regenerating reproduces them bit for bit while the simulator
is unchanged. They ship as `hiroc/assets/init_states/<suite>.npz`, written atomically:

    states_<t>      (num, D_t) float64  task t's world states (D_t: its init-state size)
    seeds_<t>       (num,) uint64       the seed each state was sampled from
    state_sizes     (10,) int64         D_t, checked against the simulator on load
    format_version  () int64
    suite           () str
    base_seed       () uint64

After a change to the simulator, regenerate them with `hiroc sim init-states`.
"""

from __future__ import annotations

import functools
import os
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from hiroc import _core
from hiroc.tasks import BDDL_ROOT, SUITES, get_task, normalize_suite
from hiroc.utils.io import atomic_write_npz
from hiroc.utils.threads import thread_map

INIT_STATES_DIR = Path(__file__).resolve().parents[1] / "assets" / "init_states"
NUM_INIT_STATES = 50
FORMAT_VERSION = 1
# a sample whose settling faults is redrawn from the next seed, at most this many times
_MAX_ATTEMPTS = 10


def regenerate_command(suite: str | None = None) -> str:
    """The shell command that rewrites the shipped init states (of one suite, or all)."""
    return "hiroc sim init-states" + (f" --suite {normalize_suite(suite)}" if suite else "")


def init_state_path(suite: str) -> Path:
    """`<INIT_STATES_DIR>/<suite>.npz` (read at call time, so tests can point it elsewhere)."""
    return INIT_STATES_DIR / f"{normalize_suite(suite)}.npz"


def state_seed(suite: str, task_id: int, index: int, base_seed: int = 0, attempt: int = 0) -> int:
    """The sampler seed of init state `index` of a task: a hash of all five numbers."""
    key = [int(base_seed), SUITES.index(normalize_suite(suite)), int(task_id), int(index)]
    return int(np.random.SeedSequence(key + [int(attempt)]).generate_state(1, np.uint64)[0])


# Training never starts from an evaluation state. Demos, RL groups and the planner's on-policy
# rollouts (hiroc.train.planner_dagger) draw fresh init states from the task's init distribution,
# each from a seed of its own stream; the fixed states' seeds hash a five-number key, these a
# four-number key led by the stream's tag, so the two sets never share a seed (and a test checks
# that the object poses differ too).
TRAINING_STREAMS = {"demos": 1, "rl": 2, "planner": 3}


def training_seed(suite: str, task_id: int, index: int, stream: str) -> int:
    """The sampler seed of training init state `index` of a task in `stream` (one of
    TRAINING_STREAMS), a 62-bit integer (the range the env pool takes)."""
    if stream not in TRAINING_STREAMS:
        raise ValueError(f"stream must be one of {', '.join(TRAINING_STREAMS)}, got {stream!r}")
    key = [TRAINING_STREAMS[stream], SUITES.index(normalize_suite(suite)), int(task_id), int(index)]
    return int(np.random.SeedSequence(key).generate_state(1, np.uint64)[0] >> np.uint64(2))


def _check_arguments(num: int, seed: int) -> None:
    if isinstance(num, bool) or not isinstance(num, (int, np.integer)) or num < 1:
        raise ValueError(f"num must be a positive integer, got {num!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")


def generate_init_states(
    suite: str,
    task_id: int,
    num: int = NUM_INIT_STATES,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Sample `num` init states of one task, deterministically in `seed`.

    Returns `(states (num, D) float64, seeds (num,) uint64)`: row i is the C++ sampler's state for
    `seeds[i]`, normally `state_seed(suite, task_id, i, seed)`; a draw whose settling faults moves
    on to the next attempt's seed. `progress(1)` is called after each state. The sampler releases
    the GIL, so tasks generate in parallel threads.
    """
    _check_arguments(num, seed)
    spec = get_task(suite, task_id)

    def fresh_env():
        return _core.TaskEnv(spec.suite, spec.task_id, str(BDDL_ROOT))

    states = np.empty((int(num), fresh_env().init_state_size), np.float64)
    seeds = np.empty(int(num), np.uint64)
    for i in range(int(num)):
        for attempt in range(_MAX_ATTEMPTS):
            seeds[i] = state_seed(spec.suite, spec.task_id, i, seed, attempt)
            try:
                # a new env per state (1 ms): a state depends on its seed alone, never on the
                # samples drawn before it
                states[i] = fresh_env().sample_init_state(int(seeds[i]))
                break
            except RuntimeError:  # a physics fault while settling: draw again
                if attempt == _MAX_ATTEMPTS - 1:
                    raise
        if progress is not None:
            progress(1)
    return states, seeds


def write_init_states(
    suite: str | None = None,
    num: int = NUM_INIT_STATES,
    seed: int = 0,
    workers: int | None = None,
    out_dir: str | os.PathLike | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[Path]:
    """Generate and write `<suite>.npz` for one suite (or all four when None).

    The 10 (or 40) tasks run in a pool of `workers` threads (default: the core's thread count);
    the files are written atomically once every task is done. Returns the files written.
    """
    _check_arguments(num, seed)
    suites = SUITES if suite is None else (normalize_suite(suite),)
    out = Path(out_dir) if out_dir is not None else INIT_STATES_DIR
    workers = _core.get_num_threads() if workers is None else int(workers)
    tasks = [(s, t) for s in suites for t in range(_core.TASKS_PER_SUITE)]
    generated = thread_map(
        lambda job: generate_init_states(job[0], job[1], num, seed, progress), tasks, workers
    )
    results = dict(zip(tasks, generated))
    return [_write_suite(out / f"{s}.npz", s, seed, results) for s in suites]


def _write_suite(path: Path, suite: str, seed: int, results: dict) -> Path:
    arrays: dict[str, np.ndarray] = {
        "format_version": np.int64(FORMAT_VERSION),
        "suite": np.str_(suite),
        "base_seed": np.uint64(seed),
    }
    sizes = []
    for t in range(_core.TASKS_PER_SUITE):
        states, seeds = results[(suite, t)]
        arrays[f"states_{t}"] = states
        arrays[f"seeds_{t}"] = seeds
        sizes.append(states.shape[1])
    arrays["state_sizes"] = np.asarray(sizes, np.int64)
    return atomic_write_npz(path, **arrays)


@functools.lru_cache(maxsize=8)
def _read_archive(path: str, identity: tuple[int, int, int]) -> dict[str, np.ndarray]:
    # keyed by (inode, mtime, size) too: an atomic rewrite is a new inode, so it is read again
    del identity
    # our own handle: np.load leaves its file open when the archive does not parse
    with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}  # read every member now: CRC errors surface here
    for a in arrays.values():
        a.flags.writeable = False
    return arrays


def load_init_states(suite: str, task_id: int, state_size: int | None = None) -> np.ndarray:
    """The fixed init states of one task: (num, D) float64, read-only.

    Checks the file against the simulator: a missing or unreadable file, another format version
    or a state size that differs from the simulator's (`state_size`, or a fresh TaskEnv's) raises
    FileNotFoundError / ValueError naming the command that regenerates it.
    """
    spec = get_task(suite, task_id)
    path = init_state_path(spec.suite)
    fix = f"regenerate them with: {regenerate_command(spec.suite)}"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no init states for suite '{spec.suite}'; {fix}")
    st = path.stat()
    try:
        arrays = _read_archive(str(path), (st.st_ino, st.st_mtime_ns, st.st_size))
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:
        raise ValueError(f"{path}: not a readable init-state archive ({e}); {fix}") from e
    key = f"states_{spec.task_id}"
    missing = [k for k in ("format_version", "state_sizes", key) if k not in arrays]
    if missing:
        raise ValueError(f"{path}: missing {', '.join(missing)}; {fix}")
    version = int(arrays["format_version"])
    if version != FORMAT_VERSION:
        raise ValueError(
            f"{path}: format version {version}, this hiroc reads {FORMAT_VERSION}; {fix}"
        )
    states = arrays[key]
    recorded = arrays["state_sizes"]
    if state_size is None:
        state_size = _core.TaskEnv(spec.suite, spec.task_id, str(BDDL_ROOT)).init_state_size
    if (
        states.dtype != np.float64
        or states.ndim != 2
        or states.shape[0] < 1
        or recorded.shape != (_core.TASKS_PER_SUITE,)
        or states.shape[1] != recorded[spec.task_id]
    ):
        raise ValueError(
            f"{path}: {key} is {states.dtype} {states.shape}, not (num, {recorded[spec.task_id]}) "
            f"float64 as recorded; {fix}"
        )
    if states.shape[1] != state_size:
        raise ValueError(
            f"{path}: task {spec.task_id}'s init states have {states.shape[1]} values but the "
            f"simulator's init state has {state_size} (the simulator changed since they were "
            f"generated); {fix}"
        )
    if not np.all(np.isfinite(states)):
        raise ValueError(f"{path}: {key} holds NaN or inf; {fix}")
    return states


def init_state(suite: str, task_id: int, index: int, state_size: int | None = None) -> np.ndarray:
    """Fixed init state `index` of a task: (D,) float64. ValueError names the valid range."""
    states = load_init_states(suite, task_id, state_size)
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
        raise ValueError(f"init state index must be an integer, got {index!r}")
    if not 0 <= index < len(states):
        raise ValueError(
            f"init state {index} is out of range: {normalize_suite(suite)} task {task_id} has "
            f"{len(states)} fixed init states (0..{len(states) - 1})"
        )
    return states[int(index)]
