"""The `hiroc` command line: one function per subcommand; `hiroc --help` lists them."""

from __future__ import annotations

# Imports inside the commands keep `hiroc --help` and the parser free of torch (start-up).
import argparse
import json
import platform
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager


def _cmd_info(args: argparse.Namespace) -> int:
    """Print the package version, the C++ core's thread count and the PyTorch build."""
    import torch

    import hiroc

    info = {
        "hiroc": hiroc.__version__,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "cuda_available": torch.cuda.is_available(),
        "core_threads": hiroc.get_num_threads(),
        "torch_threads": torch.get_num_threads(),
        "machine": platform.machine(),
    }
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        width = max(len(k) for k in info)
        for k, v in info.items():
            print(f"{k:<{width}}  {v}")
    return 0


def _cmd_tasks(args: argparse.Namespace) -> int:
    """List the LIBERO tasks: suite, id, episode limit, instruction and subgoal plan."""
    from hiroc.tasks import list_tasks

    specs = list_tasks(args.suite)
    if args.json:
        print(json.dumps([t.to_dict() for t in specs], indent=2))
        return 0
    for t in specs:
        print(f"{t.suite:<8} {t.task_id:>2}  max {t.max_steps:>3}  {t.language}")
        if args.subgoals:
            for i, s in enumerate(t.subgoals):
                print(f"{'':<17}{i + 1}. {s}")
    return 0


@contextmanager
def _progress(total: int, unit: str, show: bool = True) -> Iterator[Callable[[int], None]]:
    """A tqdm bar on stderr (shown on a terminal) whose update is safe from worker threads."""
    from tqdm import tqdm

    lock = threading.Lock()
    disable = None if show else True
    with tqdm(total=total, unit=unit, disable=disable, file=sys.stderr, dynamic_ncols=True) as bar:

        def update(n: int) -> None:
            with lock:
                bar.update(n)

        yield update


def _cmd_expert(args: argparse.Namespace) -> int:
    """Run the scripted expert on the first TRIALS fixed init states of each task of a suite (or
    of one task) and print, per task, its success rate, mean episode length and mean number of
    subgoals completed, then the suite total. Episodes run in C++ in parallel threads."""
    from hiroc import _core
    from hiroc.sim import evaluate_expert
    from hiroc.tasks import get_task, normalize_suite
    from hiroc.utils.io import atomic_write_json, check_writable_file

    suite = normalize_suite(args.suite)
    if args.json:
        check_writable_file(args.json)
    if args.task is None:
        task_ids = list(range(_core.TASKS_PER_SUITE))
    else:
        task_ids = [get_task(suite, args.task).task_id]
    with _progress(len(task_ids) * args.trials, "episode") as progress:
        report = evaluate_expert(
            suite,
            task_ids,
            trials=args.trials,
            action_noise=args.noise,
            seed=args.seed,
            workers=args.workers,
            progress=progress,
        )
    width = 60

    def row(task: str, text: str, success: str, rate: str, steps: str, subgoals: str) -> str:
        text = text if len(text) <= width else text[: width - 3] + "..."
        return f"{task:>4}  {text:<{width}}  {success:>9}  {rate:>6}  {steps:>6}  {subgoals:>9}"

    print(f"scripted expert, suite {suite}: {args.trials} trial(s) per task, noise {args.noise}")
    print(row("task", "instruction", "success", "rate", "steps", "subgoals"))
    for t in report.tasks:
        print(
            row(
                str(t.task_id),
                t.language,
                f"{t.successes}/{t.trials}",
                f"{100 * t.success_rate:.1f}%",
                f"{t.mean_steps:.1f}",
                f"{t.mean_subgoals_completed:.2f}/{t.num_subgoals}",
            )
        )
    total = report.total
    print(
        row(
            "all",
            "",
            f"{total['successes']}/{total['trials']}",
            f"{100 * total['success_rate']:.1f}%",
            f"{total['mean_steps']:.1f}",
            f"{total['mean_subgoals_completed']:.2f}",
        )
    )
    if total["physics_errors"]:
        print(f"physics faults: {total['physics_errors']} episode(s) truncated", file=sys.stderr)
    if args.json:
        atomic_write_json(args.json, report.to_dict())
        print(f"wrote {args.json}")
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    """Render the tasks' initial scenes as a contact sheet (one row per task: agentview, then
    eye-in-hand), and optionally record a scripted-expert rollout as an mp4 with the current
    subgoal written on each frame."""
    from hiroc.envs.record import contact_sheet, record_expert
    from hiroc.tasks import normalize_suite
    from hiroc.utils.io import check_writable_file

    suite = normalize_suite(args.suite)
    ids = [args.task] if args.task is not None else list(range(10))
    if args.size < 16 or args.size > 1024:
        raise ValueError(f"--size must be in 16..1024, got {args.size}")
    for path in (args.out, args.video):
        if path:
            check_writable_file(path)
    if args.out:
        sheet = contact_sheet(suite, ids, args.out, size=args.size, init_state=args.init_state)
        print(f"wrote {args.out} ({sheet.shape[1]}x{sheet.shape[0]}, {len(ids)} tasks)")
    if args.video:
        if args.task is None:
            raise ValueError("--video records one task: give --task")
        result = record_expert(
            suite, args.task, args.video, init_state=args.init_state, size=args.size
        )
        outcome = "success" if result["success"] else "failure"
        print(f"wrote {args.video} ({result['steps']} steps, expert {outcome})")
    if not args.out and not args.video:
        raise ValueError("nothing to do: give --out SHEET.png and/or --video ROLLOUT.mp4")
    return 0


def _cmd_data_generate(args: argparse.Namespace) -> int:
    """Record scripted-expert demos of a suite's tasks in LIBERO's HDF5 layout, with the subgoal
    plan and a per-step subgoal index, plus the suite's action statistics. Only successful
    episodes are kept; tasks whose file is already complete are skipped, so a killed run
    resumes, and a damaged file is made again. A file made with another --size,
    --demos-per-task or --noise is refused (use another --out)."""
    from hiroc.data import generate
    from hiroc.tasks import normalize_suite

    suite = normalize_suite(args.suite)
    ids = [args.task] if args.task is not None else list(range(10))
    with _progress(args.demos_per_task * len(ids), "demo") as advance:
        report = generate(
            suite, args.demos_per_task, args.out, ids, args.size, advance, noise=tuple(args.noise)
        )
    short = [i for i, t in report.tasks.items() if t["demos"] < args.demos_per_task]
    for task_id, t in report.tasks.items():
        state = (
            "kept (complete)" if t["skipped"] else f"{t['attempts']} episodes, {t['seconds']:.0f} s"
        )
        if t["remade"]:
            state += f"; made again: {t['remade']}"
        print(f"{suite:<8} {task_id:>2}  {t['demos']:>4} demos  {state}")
    made = sum(t["demos"] for t in report.tasks.values() if not t["skipped"])
    rate = 60 * made / report.seconds if report.seconds > 0 and made else 0.0
    print(f"{report.demos} demos in {args.out} ({made} new, {rate:.0f} demos/min)")
    if short:
        print(f"warning: the expert fell short on task(s) {short}", file=sys.stderr)
        return 1
    return 0


def _cmd_data_plan(args: argparse.Namespace) -> int:
    """Build the planner dataset D_plan (LlamaFactory sharegpt format: plan.json,
    dataset_info.json, images/) from demo files: the agentview frame, the instruction and the
    previous subgoal -> the next subgoal, at the replanning cadence and every subgoal boundary."""
    from pathlib import Path

    from hiroc.data import build_planner_dataset
    from hiroc.utils.io import check_writable

    check_writable(args.out)
    files = sorted(Path(args.demos).glob("**/*_demo.hdf5"))
    if not files:
        raise FileNotFoundError(f"{args.demos}: no *_demo.hdf5 files (run 'hiroc data generate')")
    from hiroc.config import load_preset

    replan_every = args.replan_every or load_preset(args.config, "rl").replan_every
    counts = build_planner_dataset(files, args.out, replan_every)
    print(
        f"{counts['samples']} samples from {len(files)} task files in {args.out} "
        f"({counts['duplicates']} duplicates and {counts['ambiguous']} ambiguous dropped)"
    )
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    """Supervised fine-tuning of a built-in model on demo files: the planner on D_plan (next
    subgoal, Eq. 1) or the executor on D_exe (8x7 action tokens, Eq. 2; --conditioning subgoal
    for HiRoC's alignment, instruction for the flat baseline). Checkpoints go to OUT/checkpoint/;
    run the same command again to resume a killed run. Logs go to OUT/metrics.jsonl and OUT/tb/;
    under torchrun every rank trains on its own batches and the gradients are averaged (the
    Qwen planner and the hf executor are sharded with FSDP). --backend picks the model (default:
    the preset's): the planner's are builtin and qwen2_5_vl, the executor's builtin and hf (a
    transformers VLM, Qwen2.5-VL or PaliGemma); the last two load from --model-path only."""
    import dataclasses
    from pathlib import Path

    from hiroc.config import load_preset
    from hiroc.data import ExecutorDataset, load_demo_set, planner_samples
    from hiroc.tokenizer import ActionTokenizer
    from hiroc.train import train_executor, train_planner
    from hiroc.train.executor_sft import BACKENDS as EXECUTOR_BACKENDS
    from hiroc.train.planner_sft import PLANNER_BACKENDS
    from hiroc.utils.io import check_writable

    files = sorted(Path(args.data).glob("**/*_demo.hdf5"))
    if not files:
        raise FileNotFoundError(f"{args.data}: no *_demo.hdf5 files (run 'hiroc data generate')")
    cfg = load_preset(args.config, args.model, args.set)
    replan_every = args.replan_every or load_preset(args.config, "rl", args.set).replan_every
    backends = {"planner": PLANNER_BACKENDS, "executor": EXECUTOR_BACKENDS}[args.model]
    backend = args.backend or cfg.backend
    if backend not in backends:
        raise ValueError(f"the {args.model}'s backends are {', '.join(backends)}, not {backend}")
    if backend == "builtin" and args.model_path:
        raise ValueError("--model-path is for the Hugging Face backends, not builtin")
    if backend != "builtin" and not args.model_path:
        raise ValueError(f"--backend {backend} needs --model-path (a local model folder)")
    if backend != "builtin":  # a missing or other model is named before any folder is made
        from hiroc.models import hf
        from hiroc.models.hf_executor import FAMILIES

        kinds = FAMILIES if args.model == "executor" else ("qwen2_5_vl",)
        hf.check_model_path(args.model_path, kinds, f"the {backend} {args.model}")
    check_writable(args.out)
    overrides = {
        "steps": args.steps, "lr": args.lr, "batch_size": args.batch_size, "backend": backend
    }  # fmt: skip
    cfg = dataclasses.replace(cfg, **{k: v for k, v in overrides.items() if v is not None})
    if args.keep_every < 0 or args.keep_every > cfg.steps:
        raise ValueError(
            f"--keep-every must be in [0, {cfg.steps}] (the steps), got {args.keep_every}"
        )
    if args.keep_every and backend == "qwen2_5_vl":
        raise ValueError(
            "--keep-every is for the built-in models and the hf executor, not qwen2_5_vl"
        )
    with (
        _distributed(args.device) as (rank, _, device),
        _progress(cfg.steps, "step", rank == 0) as advance,
    ):

        def progress(step: int, loss: float) -> None:
            advance(1)

        if args.model == "planner":
            samples = [s for t in load_demo_set(files) for s in planner_samples(t, replan_every)]
        if args.model == "planner" and backend == "qwen2_5_vl":
            from hiroc.train.qwen_planner_sft import QWEN_BATCH, QWEN_LR, train_qwen_planner

            # the presets' lr and batch size are for the built-in models trained from scratch;
            # LoRA on Qwen takes its own unless the flags give them
            train_qwen_planner(
                samples, args.model_path, args.out, cfg.steps,
                lr=args.lr or QWEN_LR, batch_size=args.batch_size or QWEN_BATCH, seed=cfg.seed,
                warmup=min(cfg.warmup, cfg.steps // 10), grad_clip=cfg.grad_clip,
                progress=progress, device=device, checkpoint_every=args.checkpoint_every,
            )  # fmt: skip
            losses = json.loads((Path(args.out) / "checkpoint" / "trainer.json").read_text())[
                "losses"
            ]
        elif args.model == "planner":
            _, _, losses = train_planner(
                samples,
                cfg,
                run_dir=args.out,
                checkpoint_every=args.checkpoint_every,
                progress=progress,
                device=device,
                keep_every=args.keep_every,
            )
        else:
            stats = sorted({f.parent / "action_stats.json" for f in files})
            if len(stats) != 1:
                raise ValueError(f"{args.data}: executor training takes one suite's demos")
            action_tok = ActionTokenizer.load(stats[0])
            dataset = ExecutorDataset(files, args.conditioning)
            _, _, losses = train_executor(
                dataset,
                action_tok,
                cfg,
                run_dir=args.out,
                checkpoint_every=args.checkpoint_every,
                progress=progress,
                device=device,
                model_path=args.model_path,
                keep_every=args.keep_every,
            )
    if rank == 0:  # each rank has its own batches' losses; rank 0 writes the checkpoint
        print(
            f"{args.model}: {len(losses)} steps, loss {losses[0]:.3f} -> {losses[-1]:.3f}; "
            f"checkpoint in {Path(args.out) / 'checkpoint'}"
        )
    return 0


@contextmanager
def _distributed(device: str) -> Iterator[tuple[int, int, str]]:
    """(rank, world size, this rank's device): under torchrun (WORLD_SIZE > 1) the process group
    is set up here (gloo on CPU, NCCL on CUDA, one GPU per local rank) and torn down after."""
    import os

    import torch
    import torch.distributed as dist

    _check_device(device)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1 or dist.is_initialized():
        rank_world = (dist.get_rank(), dist.get_world_size()) if dist.is_initialized() else (0, 1)
        yield (*rank_world, device)
        return
    cuda = device.startswith("cuda")
    if device == "cuda":
        device = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}"
        torch.cuda.set_device(device)
    dist.init_process_group("nccl" if cuda else "gloo")
    try:
        yield dist.get_rank(), world, device
    finally:
        dist.destroy_process_group()


def _check_device(device: str) -> None:
    """--device names a torch device this machine has, or a ValueError says why not."""
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, ValueError) as e:
        raise ValueError(f"--device {device!r} is not a torch device ({e})") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            build = "a CPU-only build" if torch.version.cuda is None else "no GPU is visible"
            raise ValueError(
                f"--device {device}: CUDA is not available (torch {torch.__version__}, {build})"
            )
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(
                f"--device {device}: there are {torch.cuda.device_count()} CUDA devices"
            )
    elif dev.type != "cpu":
        raise ValueError(f"--device {device}: only cpu and cuda are supported")


def _cmd_rl(args: argparse.Namespace) -> int:
    """Hierarchical GRPO post-training of an SFT'd executor with the frozen planner in the loop:
    groups of G envs share a task and init state, the planner rewrites each env's subgoal every
    replan_every policy calls, the executor samples 8-action chunks, and the variant's advantage
    (hiroc: w_t A_task + w_s A_sub) drives PPO-clip updates. Variants: hiroc, loss-sum, no-local,
    no-global, no-planner (flat GRPO on the instruction), no-align (RL from the flat executor),
    tgrpo. A checkpoint is written every epoch to OUT/checkpoint/ (metrics in
    OUT/metrics.jsonl, TensorBoard in OUT/tb/); run the same command again to resume. Under
    torchrun every rank runs its own env pool and seed, and DDP averages the gradients."""
    import dataclasses

    from hiroc.config import MissingSectionError, load_preset
    from hiroc.rl.trainer import train_rl
    from hiroc.train.trained import load_executor, load_planner
    from hiroc.utils.io import check_writable

    check_writable(args.out)
    cfg = load_preset(args.config, "rl", args.set)
    overrides = {
        k: v for k in ("variant", "epochs", "num_envs") if (v := getattr(args, k)) is not None
    }
    cfg = dataclasses.replace(cfg, **overrides)
    try:
        tasks = args.tasks or load_preset(args.config, "run", args.set).task_ids
    except MissingSectionError as e:  # a YAML of an rl section alone
        raise ValueError(f"{e}: give --tasks, or a run section with task_ids") from e
    if cfg.uses_planner and not args.planner:
        raise ValueError(f"variant {cfg.variant!r} needs --planner RUN_DIR")
    with _distributed(args.device) as (rank, world, device):
        executor = load_executor(args.executor, device)
        planner = load_planner(args.planner, device) if cfg.uses_planner else None
        with _progress(cfg.epochs, "epoch", show=rank == 0) as advance:

            def progress(epoch: int, row: dict) -> None:
                advance(1)

            history = train_rl(
                args.suite, executor, planner, cfg, tasks, args.out, progress, device=device
            )
    if rank == 0 and history:
        last = history[-1]
        evals = [h["eval/success"] for h in history if "eval/success" in h]
        tail = f", eval success {100 * evals[-1]:.1f}%" if evals else ""
        print(
            f"{cfg.variant}: {len(history)} epochs on {world} rank(s), tasks {tasks}, "
            f"{last['env_steps']} env "
            f"steps, rollout success {100 * last['rollout/success']:.1f}%{tail}; "
            f"checkpoint in {args.out}/checkpoint"
        )
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    """The whole framework on one suite: expert demos -> D_plan / D_exe -> planner SFT ->
    planner cross-validation -> executor alignment SFT -> hierarchical GRPO -> evaluation
    (LIBERO protocol, before and after RL) -> videos -> RUN_DIR/report.md and report.html.
    Each stage is recorded in RUN_DIR/run.json when it finishes and skipped after that; run the
    same command again to resume a killed run. The tiny preset takes about 30 minutes on a
    2-core CPU."""
    from hiroc.pipeline import Run

    run = Run(args.out, args.suite, args.preset, args.variant, args.set)
    bars: dict[str, object] = {}

    def progress(stage: str, done: int, total: int) -> None:
        from tqdm import tqdm

        bar = bars.get(stage)
        if bar is None:
            for old in bars.values():
                old.close()
            bars.clear()
            bar = bars[stage] = tqdm(
                total=total, desc=stage, disable=None, file=sys.stderr, dynamic_ncols=True
            )
        bar.n = done
        bar.refresh()

    try:
        state = run.execute(progress, log=lambda msg: print(msg, flush=True), until=args.until)
    finally:
        for bar in bars.values():
            bar.close()
    total = sum(s["seconds"] for s in state["stages"].values())
    print(f"run {args.out}: {len(state['stages'])} stages done ({total / 60:.1f} min of work)")
    if (run.out / "report.md").exists():
        print(f"report: {run.out / 'report.md'}")
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    """Evaluate a run with LIBERO's protocol (greedy decoding from the fixed init states, the
    10 no-op steps, the suite's step limit): `executor` is the SFT'd executor (before RL),
    `system` the RL'd one, both with the planner in the loop (the flat variants without).
    Prints success per task and the average (the paper's Table 1) and writes
    RUN_DIR/eval/<kind>.json. --perturb adds the zero-shot LIBERO-Plus evaluation."""
    from hiroc.pipeline import Run
    from hiroc.utils.io import lock_folder

    run = Run.open(args.run)
    wanted = args.perturb
    if wanted == ["all"]:
        from hiroc.envs.perturb import FAMILIES

        wanted = [f"{f}:3" for f in FAMILIES]
    with lock_folder(args.run):  # it writes RUN_DIR/eval/
        result, *perturbed = run.evaluate(args.kind, args.suite, args.trials, wanted)
    tasks = result["tasks"]
    print(f"| {result['kind']} | " + " | ".join(f"task {t['task_id']}" for t in tasks) + " | avg |")
    print("|---" * (len(tasks) + 2) + "|")
    rates = " | ".join(f"{100 * t['success_rate']:.1f}" for t in tasks)
    print(f"| {result['suite']} | {rates} | {100 * result['average']:.1f} |")
    for spec, rate in (perturbed[0]["perturbations"] if perturbed else {}).items():
        print(f"{spec:<16} {100 * rate:5.1f}%")
    return 0


def _cmd_eval_planner(args: argparse.Namespace) -> int:
    """5-fold cross-validation of the built-in planner over episodes (the paper's Table 2):
    next-subgoal text similarity and accuracy and whole-plan accuracy, for short, medium and
    long episodes (length tertiles) and all of them (mix). Writes the JSON to --out; with --out,
    each fold's checkpoints and scores are kept in OUT.folds/ until the end, so the same command
    resumes a killed cross-validation fold by fold."""
    import shutil
    from pathlib import Path

    from hiroc.config import load_preset
    from hiroc.train.planner_eval import cross_validate_files, format_table
    from hiroc.utils.io import atomic_write_json, check_writable_file

    work = None
    if args.out:
        check_writable_file(args.out)
        work = Path(f"{args.out}.folds")
    files = sorted(Path(args.data).glob("**/*_demo.hdf5"))
    if not files:
        raise FileNotFoundError(f"{args.data}: no *_demo.hdf5 files (run 'hiroc data generate')")
    cfg = load_preset(args.config, "planner", args.set)
    replan_every = args.replan_every or load_preset(args.config, "rl", args.set).replan_every
    with _progress(args.folds * cfg.steps, "step") as advance:
        result = cross_validate_files(
            files, cfg, args.folds, replan_every, progress=lambda *_: advance(1), work_dir=work
        )
    print(format_table(result))
    if args.out:
        atomic_write_json(args.out, result)
        shutil.rmtree(work)
        print(f"wrote {args.out}")
    return 0


def _cmd_serve(args: argparse.Namespace) -> int:
    """Serve a trained system over the network (websockets, msgpack; the protocol of openpi):
    each observation (both camera frames, the proprio, the instruction) is answered with an
    action chunk and the current subgoal, and the planner is asked on its own cadence in each
    client session. --run takes a 'hiroc run' folder (its RL'd executor, its planner and its
    preset's replanning interval); --executor and --planner take run folders of their own.
    Clients: hiroc.client.PolicyClient. Requests per second and latency are logged every
    --log-every seconds."""
    import logging
    from pathlib import Path

    from hiroc.serve import Policy, PolicyServer, run_folders
    from hiroc.train.trained import load_executor, load_planner

    replan_every = args.replan_every
    if args.run:
        if args.executor or args.planner:
            raise ValueError("give --run, or --executor (and --planner), not both")
        executor_dir, planner_dir, run_replan = run_folders(args.run)
        replan_every = replan_every or run_replan
    elif args.executor:
        executor_dir, planner_dir = Path(args.executor), args.planner and Path(args.planner)
    else:
        raise ValueError("nothing to serve: give --run RUN_DIR or --executor RUN_DIR")
    executor = load_executor(executor_dir, args.device)
    planner = load_planner(planner_dir, args.device) if planner_dir else None
    policy = Policy(
        executor,
        planner,
        replan_every=replan_every or 20,
        temperature=args.temperature or 1.0,
        greedy=args.temperature is None,
    )
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    server = PolicyServer(policy, args.host, args.port, log_every=args.log_every)
    print(f"serving {executor_dir} (planner {planner_dir or 'none'}) on {server.url}", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        server.stop()
    return 0


def _cmd_sim_init_states(args: argparse.Namespace) -> int:
    """Regenerate the fixed init states (NUM per task, deterministic in SEED) and write them
    atomically to hiroc/assets/init_states/<suite>.npz. Run after any change to the simulator:
    loading refuses files whose state size no longer matches."""
    from hiroc import _core
    from hiroc.sim import write_init_states
    from hiroc.tasks import SUITES, normalize_suite
    from hiroc.utils.io import check_writable

    # an unknown suite or an output that cannot be written fails here, before the work
    suites = SUITES if args.suite is None else (normalize_suite(args.suite),)
    if args.out:
        check_writable(args.out)
    with _progress(len(suites) * _core.TASKS_PER_SUITE * args.num, "state") as progress:
        paths = write_init_states(
            args.suite,
            args.num,
            args.seed,
            workers=args.workers,
            out_dir=args.out,
            progress=progress,
        )
    for path in paths:
        print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")
    return 0


PRESET_HELP = "tiny, small, paper or a YAML file (default tiny)"
REPLAN_HELP = "policy calls between planner queries (default: the preset's rl.replan_every)"


def _add_preset(p: argparse.ArgumentParser, flag: str) -> None:
    """The preset option and `--set SECTION.KEY=VALUE` overrides on top of it."""
    p.add_argument(flag, default="tiny", help=PRESET_HELP)
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one setting of the preset, e.g. rl.lr=1e-4 or executor.model.d_model=64 "
        "(repeatable; 'hiroc config show' lists them all)",
    )


def _cmd_config_show(args: argparse.Namespace) -> int:
    """Print a preset's resolved settings (every section, defaults filled in, --set overrides
    applied) as YAML: the file a preset of your own can start from."""
    import yaml

    from hiroc.config import resolved

    settings = resolved(args.preset, args.set)
    if args.section:
        settings = {args.section: settings[args.section]}
    print(yaml.safe_dump(settings, sort_keys=False, default_flow_style=None), end="")
    return 0


def _command_group(sub, name: str, summary: str, description: str):
    """A command with subcommands (`hiroc NAME COMMAND`); alone it prints its help and exits 2."""
    p = sub.add_parser(
        name,
        help=summary,
        description=f"{description} Run 'hiroc {name} COMMAND --help' for one command.",
    )
    p.set_defaults(func=lambda _: (p.print_help(sys.stderr), 2)[1])
    return p.add_subparsers(dest=f"{name}_command", metavar="COMMAND")


def build_parser() -> argparse.ArgumentParser:
    import hiroc
    from hiroc.config import SECTIONS, RunConfig  # torch-free: the defaults come from here
    from hiroc.sim.task_env import NO_NOISE

    parser = argparse.ArgumentParser(
        prog="hiroc",
        description=(
            "HiRoC: hierarchical post-training of vision-language-action robot policies "
            "(a frozen planner writes subgoals, an executor is trained with hierarchical GRPO)."
        ),
        epilog="Run 'hiroc COMMAND --help' for the options of one command.",
    )
    parser.add_argument("--version", action="version", version=f"hiroc {hiroc.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser(
        "info", help="show versions and the C++ core's configuration", description=_cmd_info.__doc__
    )
    p.add_argument("--json", action="store_true", help="print as JSON")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser(
        "tasks",
        help="list the 40 LIBERO tasks and their subgoal plans",
        description=_cmd_tasks.__doc__,
    )
    p.add_argument("--suite", help="spatial, object, goal or long (default: all four)")
    p.add_argument("--subgoals", action="store_true", help="also print each task's subgoal plan")
    p.add_argument("--json", action="store_true", help="print every field as JSON")
    p.set_defaults(func=_cmd_tasks)

    p = sub.add_parser(
        "expert",
        help="evaluate the scripted expert on the fixed init states",
        description=_cmd_expert.__doc__,
    )
    p.add_argument("--suite", required=True, help="spatial, object, goal or long")
    p.add_argument("--task", type=int, help="only this task id (0..9; default: all ten)")
    p.add_argument("--trials", type=int, default=50, help="init states per task (default 50)")
    p.add_argument(
        "--noise", type=float, default=0.0, help="std of the expert's action noise (default 0)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the action noise (default 0)")
    p.add_argument("--workers", type=int, help="threads (default: the core's thread count)")
    p.add_argument("--json", metavar="PATH", help="also write every episode's result here")
    p.set_defaults(func=_cmd_expert)

    p = sub.add_parser(
        "render",
        help="render the scenes as a contact sheet, or an expert rollout as an mp4",
        description=_cmd_render.__doc__,
    )
    p.add_argument("--suite", required=True, help="spatial, object, goal or long")
    p.add_argument("--task", type=int, help="only this task id (0..9; default: all ten)")
    p.add_argument("--out", metavar="SHEET.png", help="write the contact sheet here")
    p.add_argument("--video", metavar="ROLLOUT.mp4", help="record the expert on --task here")
    p.add_argument("--init-state", type=int, default=0, help="fixed init state (default 0)")
    p.add_argument("--size", type=int, default=128, help="camera image side (default 128)")
    p.set_defaults(func=_cmd_render)

    data = _command_group(
        sub,
        "data",
        "datasets: record expert demos (generate), build the planner dataset (plan)",
        "Datasets.",
    )
    q = data.add_parser(
        "generate",
        help="record scripted-expert demos in LIBERO's HDF5 layout",
        description=_cmd_data_generate.__doc__,
    )
    q.add_argument("--suite", required=True, help="spatial, object, goal or long")
    q.add_argument(
        "--demos-per-task",
        type=int,
        default=RunConfig.demos_per_task,
        help=f"demos per task (default {RunConfig.demos_per_task})",
    )
    q.add_argument("--out", required=True, metavar="DIR", help="dataset folder")
    q.add_argument("--task", type=int, help="only this task id (0..9; default: all ten)")
    q.add_argument(
        "--size",
        type=int,
        default=RunConfig.camera_size,
        help=f"camera image side (default {RunConfig.camera_size})",
    )
    q.add_argument(
        "--noise",
        type=float,
        nargs=2,
        default=list(NO_NOISE),
        metavar=("POSITION", "ROTATION"),
        help="DART: std of Gaussian noise on the translation and rotation commands the env "
        "executes while the expert's clean ones are recorded, in action units (0.05 m, "
        "0.5 rad; default 0 0: none)",
    )
    q.set_defaults(func=_cmd_data_generate)
    q = data.add_parser(
        "plan",
        help="build the planner dataset (LlamaFactory format) from demos",
        description=_cmd_data_plan.__doc__,
    )
    q.add_argument("--demos", required=True, metavar="DIR", help="folder of demo files")
    q.add_argument("--out", required=True, metavar="DIR", help="where plan.json etc. go")
    q.add_argument("--config", default="tiny", help=PRESET_HELP + "; gives the cadence")
    q.add_argument("--replan-every", type=int, help=REPLAN_HELP)
    q.set_defaults(func=_cmd_data_plan)

    p = sub.add_parser(
        "train",
        help="supervised fine-tuning of the built-in planner or executor",
        description=_cmd_train.__doc__,
    )
    p.add_argument("model", choices=("planner", "executor"), help="which model")
    _add_preset(p, "--config")
    p.add_argument("--data", required=True, metavar="DIR", help="folder of demo files")
    p.add_argument("--out", required=True, metavar="RUN_DIR", help="checkpoints go here")
    p.add_argument("--steps", type=int, help="override the preset's step count")
    p.add_argument(
        "--lr", type=float, help="override the peak learning rate (qwen2_5_vl default 2e-4)"
    )
    p.add_argument(
        "--batch-size", type=int, help="override the batch size per rank (qwen2_5_vl default 4)"
    )
    p.add_argument(
        "--conditioning",
        choices=("subgoal", "instruction"),
        default="subgoal",
        help="executor text: the current subgoal (HiRoC) or the instruction (flat)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=100,  # hiroc.train.loop.CHECKPOINT_EVERY (not imported: the parser is torch-free)
        help="steps between checkpoints (default 100; always at the end)",
    )
    p.add_argument(
        "--keep-every",
        type=int,
        default=0,
        metavar="N",
        help="also keep the checkpoint of every N-th step as OUT/snapshots/step_NNNNNN/, a run "
        "folder of its own (what --executor or --planner of hiroc rl and hiroc serve take): the "
        "model along its SFT (default 0: keep none; not for qwen2_5_vl)",
    )
    p.add_argument("--device", default="cpu", help="torch device (default cpu; cuda: bf16)")
    p.add_argument("--replan-every", type=int, help="planner: " + REPLAN_HELP)
    p.add_argument(
        "--backend",
        choices=("builtin", "qwen2_5_vl", "hf"),
        help="default: the preset's; planner: builtin or qwen2_5_vl (Qwen2.5-VL + LoRA); "
        "executor: builtin or hf (a transformers VLA); the last two need pip install hiroc[hf]",
    )
    p.add_argument("--model-path", metavar="DIR", help="qwen2_5_vl and hf: the local model folder")
    p.set_defaults(func=_cmd_train)

    from hiroc.rl.config import VARIANTS

    p = sub.add_parser(
        "rl",
        help="hierarchical GRPO post-training of the executor (planner frozen, in the loop)",
        description=_cmd_rl.__doc__,
    )
    p.add_argument("--suite", required=True, help="spatial, object, goal or long")
    _add_preset(p, "--config")
    p.add_argument("--executor", required=True, metavar="RUN_DIR", help="the SFT'd executor")
    p.add_argument("--planner", metavar="RUN_DIR", help="the SFT'd planner (not for no-planner)")
    p.add_argument("--out", required=True, metavar="RUN_DIR", help="checkpoints and logs go here")
    p.add_argument("--variant", choices=VARIANTS, help="override the preset's variant")
    p.add_argument("--epochs", type=int, help="override the preset's epoch count")
    p.add_argument("--num-envs", type=int, help="envs per rank (a multiple of the group size)")
    p.add_argument(
        "--tasks",
        nargs="+",
        type=int,
        metavar="ID",
        help="task ids (default: the preset's run.task_ids)",
    )
    p.add_argument("--device", default="cpu", help="torch device of the executor (default cpu)")
    p.set_defaults(func=_cmd_rl)

    from hiroc.pipeline import STAGES

    p = sub.add_parser(
        "run",
        help="the whole framework on one suite, stage by stage (resumable)",
        description=_cmd_run.__doc__,
    )
    p.add_argument("--suite", required=True, help="spatial, object, goal or long")
    _add_preset(p, "--preset")
    p.add_argument("--out", required=True, metavar="RUN_DIR", help="everything goes here")
    p.add_argument("--variant", choices=VARIANTS, help="RL variant (default: the preset's)")
    p.add_argument("--until", choices=STAGES, help="stop after this stage")
    p.set_defaults(func=_cmd_run)

    cfg = _command_group(sub, "config", "settings: print a preset's resolved settings", "Settings.")
    q = cfg.add_parser(
        "show", help="print a preset's resolved settings", description=_cmd_config_show.__doc__
    )
    _add_preset(q, "--preset")
    q.add_argument("--section", choices=SECTIONS, help="only this one")
    q.set_defaults(func=_cmd_config_show)

    ev = _command_group(
        sub,
        "eval",
        "evaluate a run (executor, system) or cross-validate a planner (planner)",
        "Evaluation.",
    )
    for kind in ("executor", "system"):
        q = ev.add_parser(
            kind,
            help=f"LIBERO protocol on a run's {'SFT' if kind == 'executor' else 'RL'}'d executor",
            description=_cmd_eval.__doc__,
        )
        q.add_argument("--run", required=True, metavar="RUN_DIR", help="a 'hiroc run' folder")
        q.add_argument("--suite", help="default: the run's suite (another one: zero-shot)")
        q.add_argument(
            "--trials",
            type=int,
            help="init states per task (default: the preset's eval.trials; 50 in the "
            "shipped presets, LIBERO's protocol)",
        )
        q.add_argument(
            "--perturb",
            action="append",
            metavar="FAMILY[:LEVEL]",
            help="also evaluate under a LIBERO-Plus perturbation (repeatable, or 'all')",
        )
        q.set_defaults(func=_cmd_eval, kind=kind)
    q = ev.add_parser(
        "planner",
        help="5-fold cross-validation of the built-in planner (Table 2)",
        description=_cmd_eval_planner.__doc__,
    )
    q.add_argument("--data", required=True, metavar="DIR", help="folder of demo files")
    _add_preset(q, "--config")
    q.add_argument("--folds", type=int, default=5, help="folds (default 5)")
    q.add_argument("--replan-every", type=int, help=REPLAN_HELP)
    q.add_argument("--out", metavar="JSON", help="write the result here")
    q.set_defaults(func=_cmd_eval_planner)

    p = sub.add_parser(
        "serve",
        help="serve a trained system to a robot over websockets",
        description=_cmd_serve.__doc__,
    )
    p.add_argument("--run", metavar="RUN_DIR", help="a 'hiroc run' folder")
    p.add_argument("--executor", metavar="RUN_DIR", help="an executor's run folder (SFT or RL)")
    p.add_argument("--planner", metavar="RUN_DIR", help="a planner's run folder (with --executor)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000; 0: any free one)")
    p.add_argument("--device", default="cpu", help="torch device of the models (default cpu)")
    p.add_argument(
        "--replan-every",
        type=int,
        help="policy calls between planner queries (default: the run's preset, else 20)",
    )
    p.add_argument(
        "--temperature",
        type=float,
        help="sample the action tokens at this temperature (default: greedy, as evaluation)",
    )
    p.add_argument(
        "--log-every", type=float, default=10.0, help="seconds between stats lines (default 10)"
    )
    p.set_defaults(func=_cmd_serve)

    sim = _command_group(
        sub, "sim", "simulator maintenance (init-states)", "Simulator maintenance."
    )
    q = sim.add_parser(
        "init-states",
        help="regenerate the fixed init states of one suite or all four",
        description=_cmd_sim_init_states.__doc__,
    )
    q.add_argument("--suite", help="spatial, object, goal or long (default: all four)")
    q.add_argument("--num", type=int, default=50, help="init states per task (default 50)")
    q.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    q.add_argument("--workers", type=int, help="threads (default: the core's thread count)")
    q.add_argument("--out", metavar="DIR", help="write here instead of the package's assets")
    q.set_defaults(func=_cmd_sim_init_states)
    return parser


# the commands that compute, which say what thread budget they use
_BUSY_COMMANDS = (
    "expert",
    "render",
    "data generate",
    "data plan",
    "train",
    "rl",
    "run",
    "eval executor",
    "eval system",
    "eval planner",
    "sim init-states",
)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    sub_command = next(
        (getattr(args, f"{g}_command", None) for g in ("sim", "data", "eval")
         if getattr(args, f"{g}_command", None)),
        None,
    )  # fmt: skip
    command = " ".join(c for c in (args.command, sub_command) if c)
    if command in _BUSY_COMMANDS:
        from hiroc.utils.threads import describe

        print(f"hiroc {command}: {describe()}", file=sys.stderr)
    try:
        return int(args.func(args) or 0)
    # ValueError: bad input, damaged data, other settings; OSError: an output that cannot be
    # written or is in use, a missing input
    except (ValueError, OSError) as e:
        print(f"hiroc {command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"hiroc {command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
