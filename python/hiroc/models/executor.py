"""The built-in executor: a small OpenVLA-OFT-style VLA. One conv encoder (shared by both cameras)
makes patch tokens, the proprio one token, the conditioning text (the current subgoal, or the
instruction for the flat baselines) its tokens; 56 learned action queries (8 steps x 7 dims) read
all of it through a bidirectional transformer and are decoded in parallel, one forward pass, into
256-way logits over the action bins. Trained with token cross-entropy (Eq. 2); the RL side uses
`log_prob` and `entropy` of given tokens.

    model = ExecutorModel(ExecutorConfig(), text_tokenizer.vocab_size)
    out = model.predict_action_chunk(obs, texts, action_tokenizer, temperature=1.6)
    out["tokens"], out["log_probs"], out["actions"]   # (B, 8, 7) each
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from hiroc.models.planner import ImageEncoder
from hiroc.models.text import TextTokenizer
from hiroc.tokenizer import ActionTokenizer

NUM_BINS = 256


@dataclass
class ExecutorConfig:
    d_model: int = 128
    n_layers: int = 3
    n_heads: int = 4
    patch_grid: int = 4  # per camera: patch_grid^2 tokens
    max_text: int = 48
    chunk: int = 8
    action_dim: int = 7
    proprio_dim: int = 8
    dropout: float = 0.0

    @property
    def num_action_tokens(self) -> int:
        return self.chunk * self.action_dim


class ExecutorModel(nn.Module):
    def __init__(self, config: ExecutorConfig, vocab_size: int) -> None:
        super().__init__()
        self.config = config
        d = config.d_model
        self.image = ImageEncoder(d, config.patch_grid)
        self.camera = nn.Embedding(2, d)
        self.proprio = nn.Linear(config.proprio_dim, d)
        self.embed = nn.Embedding(vocab_size, d)
        self.text_pos = nn.Parameter(torch.randn(config.max_text, d) * 0.02)
        self.queries = nn.Parameter(torch.randn(config.num_action_tokens, d) * 0.02)
        layer = nn.TransformerEncoderLayer(
            d, config.n_heads, 4 * d, config.dropout, batch_first=True, norm_first=True
        )
        self.body = nn.TransformerEncoder(layer, config.n_layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, NUM_BINS)

    def forward(self, batch: dict) -> torch.Tensor:
        """Logits (B, chunk * action_dim, 256) over the action bins."""
        a = self.image(batch["agentview"]) + self.camera.weight[0]
        e = self.image(batch["eye_in_hand"]) + self.camera.weight[1]
        p = self.proprio(batch["proprio"])[:, None]
        t = self.embed(batch["text"]) + self.text_pos[: batch["text"].shape[1]]
        b = a.shape[0]
        q = self.queries.expand(b, -1, -1)
        x = torch.cat([a, e, p, t, q], 1)
        n_before = x.shape[1] - q.shape[1]
        pad = torch.cat(
            [
                torch.zeros(b, a.shape[1] + e.shape[1] + 1, dtype=torch.bool),
                batch["text_pad"],
                torch.zeros(b, q.shape[1], dtype=torch.bool),
            ],
            1,
        )
        h = self.body(x, src_key_padding_mask=pad)
        return self.head(self.norm(h[:, n_before:]))

    def loss(self, batch: dict) -> torch.Tensor:
        """Token cross-entropy over the unpadded action tokens (Eq. 2)."""
        logits = self(batch)
        target = batch["bins"].flatten(1)  # (B, 56) in [0, 256)
        mask = batch["mask"].repeat_interleave(self.config.action_dim, 1)
        ce = F.cross_entropy(logits.transpose(1, 2), target, reduction="none")
        return (ce * mask).sum() / mask.sum().clamp(min=1)

    def log_prob(self, batch: dict, bins: torch.Tensor, temperature: float = 1.0) -> torch.Tensor:
        """Log-probabilities (B, 56) of the given bins (B, 8, 7) at `temperature`."""
        logp = F.log_softmax(self(batch) / temperature, -1)
        return logp.gather(-1, bins.flatten(1)[..., None])[..., 0]

    def entropy(self, batch: dict, temperature: float = 1.0) -> torch.Tensor:
        """Entropy (B, 56) of each action token's distribution."""
        logp = F.log_softmax(self(batch) / temperature, -1)
        return -(logp.exp() * logp).sum(-1)

    @torch.no_grad()
    def predict_action_chunk(
        self,
        obs: dict,
        texts: list[str],
        text_tokenizer: TextTokenizer,
        action_tokenizer: ActionTokenizer,
        temperature: float = 1.0,
        greedy: bool = False,
        generator: torch.Generator | None = None,
    ) -> dict[str, np.ndarray]:
        """obs: agentview / eye_in_hand (B, H, W, 3) uint8, proprio (B, 8); returns action
        tokens (the tokenizer's ids), their log-probs and the continuous actions, (B, 8, 7)."""
        device = self.head.weight.device
        batch = {
            k: v.to(device)
            for k, v in encode_inputs(obs, texts, text_tokenizer, self.config).items()
        }
        logits = (self(batch) / temperature).float().cpu()
        if greedy:
            bins = logits.argmax(-1)
        else:
            probs = F.softmax(logits, -1)
            bins = torch.multinomial(probs.flatten(0, 1), 1, generator=generator).view(
                probs.shape[:2]
            )
        logp = F.log_softmax(logits, -1).gather(-1, bins[..., None])[..., 0]
        shape = (len(texts), self.config.chunk, self.config.action_dim)
        tokens = bins.view(shape).numpy() + action_tokenizer.vocab_start
        return {
            "tokens": tokens,
            "bins": bins.view(shape).numpy(),
            "log_probs": logp.view(shape).numpy(),
            "actions": action_tokenizer.decode(tokens),
        }


def encode_inputs(obs: dict, texts: list[str], tok: TextTokenizer, config: ExecutorConfig) -> dict:
    text, pad = tok.encode_padded(texts, config.max_text, "a text (max_text)")
    return {
        "agentview": torch.as_tensor(np.asarray(obs["agentview"])),
        "eye_in_hand": torch.as_tensor(np.asarray(obs["eye_in_hand"])),
        "proprio": torch.as_tensor(np.asarray(obs["proprio"], np.float32)),
        "text": text,
        "text_pad": pad,
    }


def encode_training_batch(
    samples: list[dict], tok: TextTokenizer, action_tok: ActionTokenizer, config: ExecutorConfig
) -> dict:
    """A batch of ExecutorDataset samples: inputs plus target bins (B, 8, 7) and mask (B, 8)."""
    obs = {k: np.stack([s[k] for s in samples]) for k in ("agentview", "eye_in_hand", "proprio")}
    batch = encode_inputs(obs, [s["text"] for s in samples], tok, config)
    actions = np.stack([s["actions"] for s in samples]).astype(np.float32)
    bins = action_tok.encode(actions) - action_tok.vocab_start
    batch["bins"] = torch.as_tensor(bins)
    batch["mask"] = torch.as_tensor(np.stack([s["mask"] for s in samples]))
    return batch
