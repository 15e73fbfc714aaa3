"""The built-in executor: a small OpenVLA-OFT-style VLA sized for a CPU. It reads both camera
frames, the proprio and the conditioning text (the current subgoal, or the instruction for the
flat baselines), and decodes one chunk of 8 actions x 7 dims as 56 action tokens over 256 bins in
one forward pass. Trained with token cross-entropy (Eq. 2); the RL side uses `log_prob` and
`entropy` of given tokens.

    model = ExecutorModel(ExecutorConfig(), text_tokenizer.vocab_size)
    out = model.predict_action_chunk(obs, texts, text_tok, action_tok, temperature=1.0)
    out["tokens"], out["log_probs"], out["actions"]   # (B, 8, 7) each

The design follows what works for imitation from pixels at this size (LIBERO's BC baselines,
robomimic, RT-1):
- **Language reaches the pixels (FiLM, Perez et al. 2018).** The text is encoded once per distinct
  string in the batch; its vector scales and shifts every conv block of the camera encoder, so the
  features can pick out the object the text names.
- **Spatial detail survives.** Each camera gives spatial-softmax keypoints (the expected (x, y) of
  `keypoints` feature maps, Levine et al. 2016; robomimic) at a quarter of the image size, plus a
  `patch_grid` x `patch_grid` grid of pooled patch tokens.
- **Few tokens, so it is fast.** A bidirectional transformer reads the camera tokens, one proprio
  token, one text token and 8 step queries; each query decodes its step's 7 tokens. The
  orientation enters as a rotation matrix, which is continuous where axis-angle flips sign (a
  gripper pointing down sits at a 180-degree rotation).
- **Training-time regularisers** (`loss`): random shifts of each frame (DrQ, Kostrikov et al.
  2020), brightness and contrast jitter, and targets spread over neighbouring bins (a discretised
  Gaussian of `label_sigma` bins), since a bin off by one is nearly as good an action.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from hiroc.models.text import TextTokenizer
from hiroc.tokenizer import NUM_BINS, ActionTokenizer
from hiroc.utils.devices import to_device


@dataclass
class ExecutorConfig:
    d_model: int = 128
    n_layers: int = 3
    n_heads: int = 4
    channels: int = 64  # width of the FiLM'd conv blocks
    keypoints: int = 32  # spatial-softmax keypoints per camera
    patch_grid: int = 4  # pooled patch tokens per camera: patch_grid^2
    max_text: int = 48
    chunk: int = 8
    action_dim: int = 7
    proprio_dim: int = 8
    dropout: float = 0.0

    def __post_init__(self) -> None:
        for name in ("d_model", "n_layers", "n_heads", "channels", "keypoints", "chunk"):
            if getattr(self, name) < 1:
                raise ValueError(f"executor model: {name} must be >= 1, got {getattr(self, name)}")
        if self.d_model % self.n_heads:
            raise ValueError(
                f"executor model: d_model ({self.d_model}) must be a multiple of n_heads "
                f"({self.n_heads})"
            )
        if self.channels % 8:
            raise ValueError(
                f"executor model: channels must be a multiple of 8, got {self.channels}"
            )
        if self.proprio_dim != 8 or self.action_dim != 7:
            raise ValueError("executor model: proprio_dim is 8 and action_dim 7 (OpenVLA-OFT)")

    @property
    def num_action_tokens(self) -> int:
        return self.chunk * self.action_dim


@dataclass
class Augment:
    """Training-time augmentation and target smoothing (`ExecutorModel.loss`). The random draws
    come from the caller's generator (`draw`), so a batch is the same whenever it is made."""

    shift: float = 0.0625  # random shift, as a fraction of the image side (4 px at 64 px)
    brightness: float = 0.1  # +- added, on the [-1, 1] pixel scale
    contrast: float = 0.1  # x (1 +- contrast)
    label_sigma: float = 1.0  # Gaussian target over neighbouring bins, in bins (0: one-hot)
    # the conditioning text of a sample is the subgoal of a step up to this many steps before or
    # after it: the executor learns to act on the scene when the planner's subgoal lags or runs
    # ahead of the tracker's near a boundary (0: the sample's own step)
    subgoal_jitter: int = 0

    def __post_init__(self) -> None:
        for name in ("shift", "brightness", "contrast", "label_sigma", "subgoal_jitter"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"augment: {name} must be >= 0, got {getattr(self, name)}")
        if self.shift >= 0.5:
            raise ValueError(
                f"augment: shift is a fraction of the image side (< 0.5), got {self.shift}"
            )

    def draw(self, rng: np.random.Generator, batch: int, size: int) -> dict[str, torch.Tensor]:
        """Per-image, per-camera draws: pixel offsets `aug_shift` (2, B, 2) in [-pad, pad]
        (pad = shift * size) and `aug_gain`, `aug_bias` (2, B)."""
        pad = int(round(self.shift * size))
        u = rng.random((2, 2, batch)) * 2 - 1
        return {
            "aug_shift": torch.as_tensor(rng.integers(-pad, pad + 1, (2, batch, 2))),
            "aug_gain": torch.as_tensor(1 + u[0] * self.contrast, dtype=torch.float32),
            "aug_bias": torch.as_tensor(u[1] * self.brightness, dtype=torch.float32),
        }


class FiLMBlock(nn.Module):
    """conv -> GroupNorm -> FiLM(text) -> GELU; `residual` adds the input (same shape)."""

    def __init__(self, cin: int, cout: int, stride: int, d_text: int, depthwise: bool = False):
        super().__init__()
        if depthwise:  # a separable conv: a tenth of the multiply-adds of a full 3x3
            self.conv = nn.Sequential(
                nn.Conv2d(cin, cin, 3, stride, 1, groups=cin), nn.Conv2d(cin, cout, 1)
            )
        else:
            self.conv = nn.Conv2d(cin, cout, 3, stride, 1)
        self.norm = nn.GroupNorm(8, cout)
        self.film = nn.Linear(d_text, 2 * cout)
        nn.init.zeros_(self.film.weight)  # starts as the identity: scale 1, shift 0
        nn.init.zeros_(self.film.bias)
        self.residual = depthwise and cin == cout and stride == 1

    def forward(self, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        gamma, beta = self.film(z)[:, :, None, None].chunk(2, 1)
        y = F.gelu(self.norm(self.conv(x)) * (1 + gamma) + beta)
        return x + y if self.residual else y


def spatial_softmax(features: torch.Tensor) -> torch.Tensor:
    """(B, K, H, W) -> (B, 2K): the expected (x, y) in [-1, 1] of each map's softmax."""
    b, k, h, w = features.shape
    attn = F.softmax(features.flatten(2), -1).view(b, k, h, w)
    ys = torch.linspace(-1, 1, h, device=features.device, dtype=attn.dtype)
    xs = torch.linspace(-1, 1, w, device=features.device, dtype=attn.dtype)
    x = (attn.sum(2) * xs).sum(-1)
    y = (attn.sum(3) * ys).sum(-1)
    return torch.stack([x, y], -1).flatten(1)


class CameraEncoder(nn.Module):
    """(B, H, W, 3) uint8 (or float on [-1, 1]) and the text vector -> (B, 1 + grid^2, d):
    a keypoint token, then the pooled patch tokens. Any image size works."""

    def __init__(self, cfg: ExecutorConfig) -> None:
        super().__init__()
        c, d = cfg.channels, cfg.d_model
        self.stem = nn.Sequential(nn.Conv2d(3, c // 2, 5, 2, 2), nn.GroupNorm(8, c // 2), nn.GELU())
        self.down = FiLMBlock(c // 2, c, 2, d)  # H/4
        self.mix = FiLMBlock(c, c, 1, d, depthwise=True)
        self.keypoint_maps = nn.Conv2d(c, cfg.keypoints, 1)
        self.keypoint_token = nn.Linear(2 * cfg.keypoints, d)
        self.top = FiLMBlock(c, d, 2, d)  # H/8
        self.grid = cfg.patch_grid
        self.pos = nn.Parameter(torch.randn(1 + cfg.patch_grid**2, d) * 0.02)

    def forward(self, images: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        x = self.mix(self.down(self.stem(images), z), z)
        kp = self.keypoint_token(spatial_softmax(self.keypoint_maps(x)))[:, None]
        patches = F.adaptive_avg_pool2d(self.top(x, z), self.grid).flatten(2).transpose(1, 2)
        return torch.cat([kp, patches], 1) + self.pos


class TextEncoder(nn.Module):
    """(U, T) ids and padding mask -> (U, d): token embeddings, one self-attention layer, and
    the mean over the unpadded tokens."""

    def __init__(self, cfg: ExecutorConfig, vocab_size: int) -> None:
        super().__init__()
        d = cfg.d_model
        self.embed = nn.Embedding(vocab_size, d)
        self.pos = nn.Parameter(torch.randn(cfg.max_text, d) * 0.02)
        self.layer = nn.TransformerEncoderLayer(
            d, cfg.n_heads, 2 * d, 0.0, batch_first=True, norm_first=True
        )
        self.norm = nn.LayerNorm(d)

    def forward(self, ids: torch.Tensor, pad: torch.Tensor) -> torch.Tensor:
        h = self.layer(self.embed(ids) + self.pos[: ids.shape[1]], src_key_padding_mask=pad)
        keep = (~pad).unsqueeze(-1).to(h.dtype)
        return self.norm((h * keep).sum(1) / keep.sum(1).clamp(min=1))


def proprio_features(proprio: torch.Tensor) -> torch.Tensor:
    """(B, 8) eef position, axis-angle, fingers -> (B, 14): position, the rotation matrix
    (Rodrigues), fingers."""
    pos, aa, fingers = proprio[:, :3], proprio[:, 3:6], proprio[:, 6:8]
    angle = aa.norm(dim=1, keepdim=True)
    axis = aa / angle.clamp(min=1e-8)
    x, y, z = axis.unbind(1)
    zero = torch.zeros_like(x)
    k = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], 1).view(-1, 3, 3)
    s, c = torch.sin(angle)[..., None], torch.cos(angle)[..., None]
    eye = torch.eye(3, device=proprio.device, dtype=proprio.dtype).expand_as(k)
    rot = eye + s * k + (1 - c) * (k @ k)
    return torch.cat([pos, rot.flatten(1), fingers], 1)


CAMERAS = ("agentview", "eye_in_hand")


class ActionChunkPolicy(nn.Module):
    """What every executor backend shares on top of its `forward(batch, images=None)` (logits
    (B, chunk * action_dim, 256) over the action bins) and `encode_texts(texts, tokenizer)` (a
    dict of per-text tensors, row i for texts[i]): the input batch, the SFT loss, log-probs,
    entropies and sampling. Subclasses set `config` (chunk, action_dim, num_action_tokens)."""

    config: ExecutorConfig

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def encode_inputs(self, obs: dict, texts: list[str], tok) -> dict:
        """The model's input batch (CPU tensors) from observations and conditioning texts:
        obs agentview / eye_in_hand (B, H, W, 3) uint8 and proprio (B, 8). Every executor
        backend has this method; RL and evaluation build their batches with it. A text longer
        than the model reads keeps its first tokens: a planner's free text has no length bound
        (SFT's texts are checked, not cut)."""
        return {
            "agentview": torch.as_tensor(np.asarray(obs["agentview"])),
            "eye_in_hand": torch.as_tensor(np.asarray(obs["eye_in_hand"])),
            "proprio": torch.as_tensor(np.asarray(obs["proprio"], np.float32)),
            **self.encode_texts(texts, tok, truncate=True),
        }

    def loss(self, batch: dict, label_sigma: float = 0.0) -> torch.Tensor:
        """Cross-entropy over the unpadded action tokens (Eq. 2), against targets spread over
        neighbouring bins when `label_sigma` > 0; frames are augmented where the batch carries
        `Augment.draw`'s keys."""
        images = None
        if "aug_shift" in batch:
            images = tuple(
                augment_images(
                    to_float_images(batch[key]),
                    batch["aug_shift"][cam],
                    batch["aug_gain"][cam],
                    batch["aug_bias"][cam],
                )
                for cam, key in enumerate(CAMERAS)
            )
        logits = self(batch, images)
        target = batch["bins"].flatten(1)  # (B, 56) in [0, 256)
        mask = batch["mask"].repeat_interleave(self.config.action_dim, 1).float()
        logp = F.log_softmax(logits.float(), -1)
        if label_sigma > 0:
            ce = -(soft_targets(target, label_sigma) * logp).sum(-1)
        else:
            ce = -logp.gather(-1, target[..., None])[..., 0]
        return (ce * mask).sum() / mask.sum().clamp(min=1)

    def log_prob(self, batch: dict, bins: torch.Tensor, temperature: float = 1.0) -> torch.Tensor:
        """Log-probabilities (B, 56) of the given bins (B, 8, 7) at `temperature`."""
        logp = F.log_softmax(self(batch).float() / temperature, -1)
        return logp.gather(-1, bins.flatten(1)[..., None])[..., 0]

    def entropy(self, batch: dict, temperature: float = 1.0) -> torch.Tensor:
        """Entropy (B, 56) of each action token's distribution."""
        logp = F.log_softmax(self(batch).float() / temperature, -1)
        return -(logp.exp() * logp).sum(-1)

    @torch.no_grad()
    def predict_action_chunk(
        self,
        obs: dict,
        texts: list[str],
        text_tokenizer,
        action_tokenizer: ActionTokenizer,
        temperature: float = 1.0,
        greedy: bool = False,
        generator: torch.Generator | None = None,
    ) -> dict[str, np.ndarray]:
        """obs: agentview / eye_in_hand (B, H, W, 3) uint8, proprio (B, 8); returns action
        tokens (the tokenizer's ids), their log-probs and the continuous actions, (B, 8, 7).
        The batch reaches the model's device through pinned memory, sampling runs there, and
        only the sampled bins and their log-probs come back."""
        batch = to_device(self.encode_inputs(obs, texts, text_tokenizer), self.device)
        logits = self(batch).float() / temperature
        if greedy:
            bins = logits.argmax(-1)
        else:
            probs = F.softmax(logits, -1).flatten(0, 1)
            bins = torch.multinomial(probs, 1, generator=_on_device(generator, logits.device))
            bins = bins.view(logits.shape[:2])
        logp = F.log_softmax(logits, -1).gather(-1, bins[..., None])[..., 0]
        shape = (len(texts), self.config.chunk, self.config.action_dim)
        bins = bins.view(shape).cpu().numpy()
        tokens = bins + action_tokenizer.vocab_start
        return {
            "tokens": tokens,
            "bins": bins,
            "log_probs": logp.view(shape).cpu().numpy(),
            "actions": action_tokenizer.decode(tokens),
        }


def _on_device(generator: torch.Generator | None, device: torch.device):
    """A generator on `device` for sampling there: the CPU generator itself, or one seeded from
    it (a host-side draw, so the GPU is not waited on)."""
    if generator is None or device.type == "cpu":
        return generator
    seed = int(torch.randint(2**62, (1,), generator=generator))
    return torch.Generator(device).manual_seed(seed)


class ExecutorModel(ActionChunkPolicy):
    def __init__(self, config: ExecutorConfig, vocab_size: int) -> None:
        super().__init__()
        self.config = config
        d = config.d_model
        self.text = TextEncoder(config, vocab_size)
        self.camera = nn.ModuleList([CameraEncoder(config), CameraEncoder(config)])
        self.proprio = nn.Sequential(nn.Linear(14, d), nn.GELU(), nn.Linear(d, d))
        self.text_token = nn.Linear(d, d)
        self.queries = nn.Parameter(torch.randn(config.chunk, d) * 0.02)
        layer = nn.TransformerEncoderLayer(
            d, config.n_heads, 4 * d, config.dropout, batch_first=True, norm_first=True
        )
        self.body = nn.TransformerEncoder(layer, config.n_layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, config.action_dim * NUM_BINS)

    def encode_texts(self, texts: list[str], tok: TextTokenizer, truncate: bool = False) -> dict:
        text, pad = tok.encode_padded(
            texts, self.config.max_text, "a text (max_text)", truncate=truncate
        )
        return {"text": text, "text_pad": pad}

    def checkpoint_fields(self, tok: TextTokenizer) -> dict:
        """What a checkpoint needs besides the weights to rebuild this model."""
        return {"tokenizer": tok.to_json(), "executor_model": asdict(self.config)}

    def encode_text(self, ids: torch.Tensor, pad: torch.Tensor) -> torch.Tensor:
        """(B, d): each distinct row of `ids` is encoded once (a batch holds few texts)."""
        unique, inverse = torch.unique(ids, dim=0, return_inverse=True)
        unique_pad = pad.new_zeros(unique.shape)
        unique_pad[inverse] = pad  # rows equal in ids are equal in pad
        return self.text(unique, unique_pad)[inverse]

    def forward(self, batch: dict, images: tuple[torch.Tensor, torch.Tensor] | None = None):
        """Logits (B, chunk * action_dim, 256) over the action bins. `images` replaces the
        (augmented) frames as float tensors on [-1, 1], (B, 3, H, W)."""
        z = self.encode_text(batch["text"], batch["text_pad"])
        if images is None:
            images = tuple(to_float_images(batch[k]) for k in CAMERAS)
        cams = [enc(img, z) for enc, img in zip(self.camera, images)]
        p = self.proprio(proprio_features(batch["proprio"].float()))[:, None]
        t = self.text_token(z)[:, None]
        q = self.queries.expand(z.shape[0], -1, -1)
        h = self._queries_out(torch.cat([*cams, p, t, q], 1))
        logits = self.head(self.norm(h))  # (B, chunk, action_dim * 256)
        return logits.view(z.shape[0], self.config.num_action_tokens, NUM_BINS)

    def _queries_out(self, x: torch.Tensor) -> torch.Tensor:
        """The body's output at the step queries (the last `chunk` rows). The last layer
        computes only those rows: nothing reads the others' outputs, so their attention queries
        and feed-forward are skipped, with the same values (a tenth of the SFT step). The
        layers are pre-norm (`norm_first`), as `__init__` builds them."""
        *layers, last = self.body.layers
        for layer in layers:
            x = layer(x)
        h = last.norm1(x)
        k = self.config.chunk
        y = x[:, -k:] + last.dropout1(last.self_attn(h[:, -k:], h, h, need_weights=False)[0])
        return y + last._ff_block(last.norm2(y))


def to_float_images(images: torch.Tensor) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float on [-1, 1]."""
    return images.permute(0, 3, 1, 2).float() / 127.5 - 1.0


def augment_images(x: torch.Tensor, shift: torch.Tensor, gain: torch.Tensor, bias: torch.Tensor):
    """(B, 3, H, W) floats on [-1, 1], shifted by `shift` (B, 2) pixels (dy, dx; replicate
    padding, then a crop back to size), then contrast `gain` and brightness `bias` (B,) around
    each image's mean."""
    b, _, h, w = x.shape
    if bool(shift.any()):  # False for an empty batch too
        # replicate padding and a crop read row clamp(r + dy) and column clamp(c + dx): one
        # gather for the batch, on the (B, H, W, 3) view, so the frames keep the channels-last
        # layout that `to_float_images` gives them (the convolutions run faster on it)
        shift = shift.to(x.device)
        rows = (torch.arange(h, device=x.device) + shift[:, :1]).clamp(0, h - 1)
        cols = (torch.arange(w, device=x.device) + shift[:, 1:]).clamp(0, w - 1)
        batch = torch.arange(b, device=x.device)[:, None, None]
        x = x.permute(0, 2, 3, 1)[batch, rows[:, :, None], cols[:, None, :]].permute(0, 3, 1, 2)
    mean = x.mean((1, 2, 3), keepdim=True)
    g, c = gain.view(b, 1, 1, 1).to(x), bias.view(b, 1, 1, 1).to(x)
    return ((x - mean) * g + mean + c).clamp(-1, 1)


def soft_targets(target: torch.Tensor, sigma: float) -> torch.Tensor:
    """(..., 256) target distributions: a Gaussian of `sigma` bins around each target bin,
    cut at the ends of the range and normalised (rows of `_soft_target_table`)."""
    return _soft_target_table(float(sigma), target.device)[target]


@functools.lru_cache(maxsize=8)
def _soft_target_table(sigma: float, device: torch.device) -> torch.Tensor:
    """(256, 256): row i is the target distribution around bin i. Made once: a batch's own
    Gaussians took about 6% of the small executor's SFT step."""
    bins = torch.arange(NUM_BINS, device=device, dtype=torch.float32)
    d = bins - bins[:, None]
    q = torch.exp(-0.5 * (d / sigma) ** 2) * (d.abs() <= 3 * sigma)
    return q / q.sum(-1, keepdim=True)


def encode_training_batch(
    model: ExecutorModel, samples: list[dict], tok: TextTokenizer, action_tok: ActionTokenizer
) -> dict:
    """A batch of ExecutorDataset samples: inputs plus target bins (B, 8, 7) and mask (B, 8)."""
    obs = {k: np.stack([s[k] for s in samples]) for k in ("agentview", "eye_in_hand", "proprio")}
    batch = model.encode_inputs(obs, [s["text"] for s in samples], tok)
    actions = np.stack([s["actions"] for s in samples]).astype(np.float32)
    bins = action_tok.encode(actions) - action_tok.vocab_start
    batch["bins"] = torch.as_tensor(bins)
    batch["mask"] = torch.as_tensor(np.stack([s["mask"] for s in samples]))
    return batch


@dataclass
class TrainedExecutor:
    """A trained executor as rollouts use it, with the tokenizers and conditioning it was
    trained with."""

    model: ActionChunkPolicy  # ExecutorModel, or the hf backend's HfExecutor
    tokenizer: Any  # the model's text tokenizer: a TextTokenizer, or the VLM folder's
    action_tokenizer: ActionTokenizer
    conditioning: str  # "subgoal" (HiRoC) or "instruction" (flat)
    image_size: int
