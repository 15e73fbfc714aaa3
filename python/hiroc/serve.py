"""Serving a trained system to a robot (`hiroc serve`): a websocket server that answers an
observation (both camera frames, the proprio, the instruction) with an action chunk and the
current subgoal. The wire format and the client are in `hiroc.client`.

    policy = Policy(load_executor("runs/rl"), load_planner("runs/planner"), replan_every=20)
    server = PolicyServer(policy, port=8000).start()      # or .serve_forever()
    session = PolicySession(policy, seed=0)               # the same answers, in process
    session.act({"agentview": img, "eye_in_hand": wrist, "proprio": state, "instruction": text})

Each connection is one session with its own episode state: the planner is asked at its first
call and every `replan_every` calls after, with the instruction and the subgoal it wrote last,
as in the RL rollouts; an observation with "reset": true (and an optional "seed") starts a new
episode. Model calls from several sessions take turns. A request that cannot be answered (a
missing field, a wrong image size or dtype, a NaN) gets {"error": message} and the session goes
on. Every `log_every` seconds the server logs requests per second and latency percentiles.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from hiroc.client import pack, unpack
from hiroc.models.executor import TrainedExecutor
from hiroc.models.planner import TrainedPlanner
from hiroc.models.prompts import PLANNER_CAMERAS, planner_prompt
from hiroc.pipeline import Run

log = logging.getLogger("hiroc.serve")
PROTOCOL = "hiroc-policy/1"


@dataclass
class Policy:
    """A trained system as the server runs it. Without a planner the executor reads the
    instruction (it must be instruction-conditioned). `greedy` takes the argmax bins, as
    evaluation does; otherwise actions are sampled at `temperature`."""

    executor: TrainedExecutor
    planner: TrainedPlanner | None = None
    replan_every: int = 20
    temperature: float = 1.0
    greedy: bool = True
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def __post_init__(self) -> None:
        if self.planner is None and self.executor.conditioning == "subgoal":
            raise ValueError("a subgoal-conditioned executor needs a planner to write its text")
        if self.planner is not None and self.planner.image_size != self.executor.image_size:
            raise ValueError(
                f"the planner was trained on {self.planner.image_size}px frames and the "
                f"executor on {self.executor.image_size}px"
            )
        if self.replan_every < 1 or self.temperature <= 0:
            raise ValueError("replan_every must be >= 1 and temperature > 0")

    def metadata(self) -> dict:
        return {
            "protocol": PROTOCOL,
            "image_size": self.executor.image_size,
            "chunk": self.executor.model.config.chunk,
            "action_dim": self.executor.model.config.action_dim,
            "conditioning": self.executor.conditioning,
            "planner": self.planner is not None,
            "replan_every": self.replan_every,
            "greedy": self.greedy,
            "temperature": self.temperature,
        }


def check_observation(obs, image_size: int) -> dict:
    """The observation's fields as the executor takes them, or a ValueError that says what is
    wrong: agentview and eye_in_hand (image_size, image_size, 3) uint8, proprio (8,) finite,
    instruction a non-empty string."""
    if not isinstance(obs, dict):
        raise ValueError(f"an observation is a map, got {type(obs).__name__}")
    missing = [k for k in ("agentview", "eye_in_hand", "proprio", "instruction") if k not in obs]
    if missing:
        raise ValueError(f"missing field(s): {', '.join(missing)}")
    out = {}
    for cam in PLANNER_CAMERAS:
        image = obs[cam]
        want = (image_size, image_size, 3)
        if not isinstance(image, np.ndarray) or image.shape != want or image.dtype != np.uint8:
            got = (
                f"{image.dtype} {image.shape}"
                if isinstance(image, np.ndarray)
                else type(image).__name__
            )
            raise ValueError(f"{cam} must be a uint8 array of shape {want}, got {got}")
        out[cam] = image
    proprio = obs["proprio"]
    if not isinstance(proprio, np.ndarray) or proprio.shape != (8,):
        got = proprio.shape if isinstance(proprio, np.ndarray) else type(proprio).__name__
        raise ValueError(f"proprio must be an array of shape (8,), got {got}")
    if proprio.dtype.kind not in "iuf" or not np.isfinite(proprio).all():
        raise ValueError("proprio must be finite real numbers (NaN or inf found)")
    out["proprio"] = proprio.astype(np.float32)
    text = obs["instruction"]
    if not isinstance(text, str) or not text.strip():
        raise ValueError("instruction must be a non-empty string")
    out["instruction"] = text
    return out


class PolicySession:
    """One client's episode: its call count, the planner's last subgoal and the sampling
    generator (seeded by `seed`, so a session gives the same actions wherever it runs)."""

    def __init__(self, policy: Policy, seed: int = 0) -> None:
        self.policy = policy
        self.reset(seed)

    def reset(self, seed: int = 0) -> None:
        self.calls = 0
        self.subgoal: str | None = None
        self.generator = torch.Generator().manual_seed(int(seed))

    def act(self, observation: dict) -> dict:
        """The action chunk (8, 7) float32 for one observation and the text the executor read;
        raises ValueError for an observation it cannot take."""
        p = self.policy
        obs = check_observation(observation, p.executor.image_size)
        replanned = p.planner is not None and self.calls % p.replan_every == 0
        ex = p.executor
        with p.lock:
            if replanned:
                prompt = planner_prompt(obs["instruction"], self.subgoal)
                views = torch.as_tensor(np.stack([obs[c] for c in PLANNER_CAMERAS])[None])
                self.subgoal = p.planner.model.generate(views, [prompt], p.planner.tokenizer)[0]
            text = obs["instruction"] if p.planner is None else self.subgoal
            out = ex.model.predict_action_chunk(
                {k: obs[k][None] for k in ("agentview", "eye_in_hand", "proprio")},
                [text],
                ex.tokenizer,
                ex.action_tokenizer,
                temperature=p.temperature,
                greedy=p.greedy,
                generator=self.generator,
            )
        self.calls += 1
        return {
            "actions": out["actions"][0].astype(np.float32),
            "subgoal": text,
            "call": self.calls - 1,
            "replanned": replanned,
        }


def run_folders(run_dir: str | os.PathLike) -> tuple[Path, Path | None, int]:
    """What `hiroc serve --run` serves from a 'hiroc run' folder: its RL'd executor (its SFT'd
    one before RL has run), its planner when the run's variant uses one, and the preset's
    replanning interval."""
    run = Run.open(run_dir)  # the preset with the run's overrides (its replan_every included)
    out, rl = run.out, run.rl
    executor = out / "rl" if (out / "rl" / "checkpoint").is_dir() else out / "executor"
    planner = run.planner_folder if rl.uses_planner else None
    for folder in (executor, planner):  # each folder is named after the stage that writes it
        if folder is not None and not (folder / "checkpoint").is_dir():
            raise ValueError(
                f"{run_dir}: its {folder.name} stage has not run yet, so there is no "
                f"{folder.name} to serve; resume the run first (the `hiroc run` command that "
                f"made it, with --until {folder.name})"
            )
    return executor, planner, rl.replan_every


class _Stats:
    """Requests and latencies since the last log line."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.latencies: list[float] = []
        self.errors = 0
        self.since = time.perf_counter()
        self.total = 0

    def add(self, seconds: float, error: bool) -> None:
        with self.lock:
            self.latencies.append(seconds)
            self.errors += error
            self.total += 1

    def take(self) -> dict:
        with self.lock:
            now = time.perf_counter()
            lat = np.asarray(self.latencies) * 1e3
            out = {
                "requests": len(lat),
                "errors": self.errors,
                "requests_per_s": len(lat) / max(now - self.since, 1e-9),
                "latency_ms_p50": float(np.percentile(lat, 50)) if len(lat) else 0.0,
                "latency_ms_p95": float(np.percentile(lat, 95)) if len(lat) else 0.0,
            }
            self.latencies, self.errors, self.since = [], 0, now
            return out


class PolicyServer:
    """The websocket server of `policy` on host:port (port 0: any free port; `port` then holds
    the one taken)."""

    def __init__(
        self,
        policy: Policy,
        host: str = "127.0.0.1",
        port: int = 8000,
        log_every: float = 10.0,
    ) -> None:
        from websockets.sync.server import serve

        self.policy = policy
        self.log_every = log_every
        self.stats = _Stats()
        self._server = serve(self._session, host, port, max_size=None, compression=None)
        self.host, self.port = self._server.socket.getsockname()[:2]
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _session(self, connection) -> None:
        session = PolicySession(self.policy)
        peer = connection.remote_address
        log.info("session opened from %s", peer)
        connection.send(pack(self.policy.metadata()))
        for message in connection:
            t0 = time.perf_counter()
            error = False
            try:
                request = unpack(message)
                if isinstance(request, dict) and request.get("reset"):
                    session.reset(int(request.get("seed", 0)))
                reply = session.act(request)
            except Exception as e:  # every bad request gets a reply, never a crash
                error = True
                reply = {"error": f"{type(e).__name__}: {e}"}
                if not isinstance(e, ValueError):
                    log.exception("request failed")
            connection.send(pack(reply))
            self.stats.add(time.perf_counter() - t0, error)
        log.info("session closed from %s", peer)

    def _log_stats(self) -> None:
        while not self._stop.wait(self.log_every):
            s = self.stats.take()
            if s["requests"]:
                log.info(
                    "%d requests, %.1f req/s, latency p50 %.1f ms p95 %.1f ms, %d errors",
                    s["requests"], s["requests_per_s"], s["latency_ms_p50"],
                    s["latency_ms_p95"], s["errors"],
                )  # fmt: skip

    def serve_forever(self) -> None:
        """Serves until `stop` (or Ctrl-C)."""
        logger = threading.Thread(target=self._log_stats, daemon=True)
        logger.start()
        self._threads.append(logger)
        log.info("serving %s on %s", PROTOCOL, self.url)
        self._server.serve_forever()

    def start(self) -> PolicyServer:
        """Serves from a background thread; returns self."""
        thread = threading.Thread(target=self.serve_forever, daemon=True)
        thread.start()
        self._threads.append(thread)
        return self

    def stop(self) -> None:
        self._stop.set()
        self._server.shutdown()
        for thread in self._threads:
            thread.join(timeout=10)

    def __enter__(self) -> PolicyServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
