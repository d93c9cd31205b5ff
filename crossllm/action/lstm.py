"""PTAE's action modules: a bidirectional LSTM encoder and an autoregressive LSTM decoder.

Joint and vision values are expected normalised to [-1, 1] (see crossllm.data.normalize);
the decoder ends in tanh for that reason.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import accumulate

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .bptt import DecoderRecurrence


@dataclass
class ActionBatch:
    """A padded batch of action inputs for one mode signal.

    ``features``: (B, T, V+J) the encoder input, vision then joints per step (PTAE's order).
    ``lengths``: (B,) valid steps. ``decoder_vision``: (B, S, V) the vision fed to the decoder
    at each of the S output steps (PTAE feeds vision and predicts joints; the scene protocol
    feeds the first frame at every step). ``first_joints``: (B, J) the joints the decoder
    starts from. ``output_lengths``: (B,) valid output steps, the first frame included (the
    scene protocol: the horizon); None: ``lengths``, the output as long as the input.
    """

    features: Tensor
    lengths: Tensor
    decoder_vision: Tensor
    first_joints: Tensor
    output_lengths: Tensor | None = None

    @property
    def mask(self) -> Tensor:
        steps = torch.arange(self.features.shape[1], device=self.features.device)
        return steps[None, :] < self.lengths[:, None]

    @property
    def out_lengths(self) -> Tensor:
        return self.lengths if self.output_lengths is None else self.output_lengths

    @property
    def output_mask(self) -> Tensor:
        """(B, S): the valid output steps (step 0 is the given first frame)."""
        steps = torch.arange(self.decoder_vision.shape[1], device=self.decoder_vision.device)
        return steps[None, :] < self.out_lengths[:, None].to(steps.device)

    @property
    def output_steps(self) -> int:
        """Steps the decoder predicts (after the given first frame)."""
        return int(self.decoder_vision.shape[1]) - 1

    def to(self, device) -> "ActionBatch":
        return ActionBatch(*(None if t is None else t.to(device)
                             for t in (self.features, self.lengths, self.decoder_vision, self.first_joints,
                                       self.output_lengths)))

    def __len__(self) -> int:
        return self.features.shape[0]

    def take(self, rows) -> "ActionBatch":
        """Rows ``rows`` (in that order), cut to the longest of them (the decoder runs that many steps)."""
        idx = torch.as_tensor(list(rows), dtype=torch.long, device=self.lengths.device)
        n, m = int(self.lengths[idx].max()), int(self.out_lengths[idx].max())
        return ActionBatch(self.features[idx, :n], self.lengths[idx], self.decoder_vision[idx, :m],
                           self.first_joints[idx], None if self.output_lengths is None else self.output_lengths[idx])


# Sequences are encoded in groups of similar length (lengths rounded up to a multiple of
# LENGTH_BUCKET steps), each padded only to its own longest member: a CLANT batch of 64
# (lengths 40, 50, 60, 85) gives 3 groups and 3 % padded steps instead of 34 %. Each group
# is a chain of sequential LSTM steps whatever its size, so a group is only split off once
# it has MIN_GROUP rows; fewer rows run together (translate's few distinct inputs).
LENGTH_BUCKET = 16
MIN_GROUP = 16


def _length_groups(lengths: list[int]) -> list[list[int]]:
    """Row indices grouped by length bucket, shortest first; small groups join the next."""
    bucket = lambda i: (lengths[i] + LENGTH_BUCKET - 1) // LENGTH_BUCKET  # noqa: E731
    groups: list[list[int]] = [[]]
    for i in sorted(range(len(lengths)), key=lengths.__getitem__):
        if len(groups[-1]) >= MIN_GROUP and bucket(i) != bucket(groups[-1][-1]):
            groups.append([])
        groups[-1].append(i)
    return groups


# CPU autocast runs the fused LSTM layer in bf16 through oneDNN, which has such a kernel only
# with AVX-512; elsewhere (AVX2 laptops and servers) it fails to build one, so the encoder's
# LSTM runs in fp32 there (tests/test_cache.py's bf16 test, on such a machine).
_CPU_LOW_PRECISION_LSTM = torch.backends.cpu.get_cpu_capability().startswith("AVX512")


class ActionEncoder(nn.Module):
    """Bidirectional LSTM over [vision ⊕ joints]; padded steps never reach a valid output.

    The result equals running ``self.lstm`` on packed sequences, computed with less work:
    - identical inputs in a batch are encoded once (translate's "at rest" input has one
      row per length; the encoder has no dropout, so this changes nothing);
    - sequences run in length groups, one fused full-length LSTM call per layer and
      direction, the backward direction on each sequence reversed within its own length
      (its padding stays at the end, where it cannot influence earlier steps).
    Why not ``pack_padded_sequence``: on CPU its backward pass zero-fills and accumulates
    a gradient of the whole packed input at every time step, O(T x sum of lengths) memory
    traffic that took most of a training step (docs/history/benchmarks-2026-12.md). ``self.lstm`` owns the
    weights, so checkpoints keep their parameter names.
    """

    def __init__(self, input_size: int, hidden: int = 256, layers: int = 2):
        super().__init__()
        self.lstm = nn.LSTM(input_size, hidden, num_layers=layers, batch_first=True, bidirectional=True)
        self.output_size = 2 * hidden

    def forward(self, features: Tensor, lengths: Tensor) -> Tensor:
        b, t, _ = features.shape
        lengths = lengths.to(features.device)
        key = torch.cat([features.reshape(b, -1), lengths[:, None].to(features.dtype)], 1)
        unique, inverse = torch.unique(key, dim=0, return_inverse=True)
        if len(unique) < b and not features.requires_grad:  # encode each distinct input once
            first = torch.full((len(unique),), b, dtype=torch.long, device=features.device)
            first = first.scatter_reduce(0, inverse, torch.arange(b, device=features.device), "amin")
            return self.forward(features[first], lengths[first])[inverse]
        out = None
        for rows in _length_groups(lengths.tolist()):
            idx = torch.tensor(rows, device=features.device)
            n = int(lengths[idx].max())
            part = F.pad(self._encode(features[idx, :n], lengths[idx]), (0, 0, 0, t - n))
            if out is None:  # the LSTM's dtype, not the input's: bf16 under autocast
                out = part.new_zeros(b, t, self.output_size)
            out = out.index_put((idx,), part)
        return out  # (B, T, 2H), zeros at padded steps

    def _encode(self, features: Tensor, lengths: Tensor) -> Tensor:
        steps = torch.arange(features.shape[1], device=features.device)[None]
        valid = steps < lengths[:, None]
        # the index that reverses each sequence's valid part and leaves its padding in place
        rev = torch.where(valid, lengths[:, None] - 1 - steps, steps).unsqueeze(-1)
        flip = lambda x: x.gather(1, rev.expand(-1, -1, x.shape[-1]))  # noqa: E731
        x = features
        for layer in range(self.lstm.num_layers):
            x = torch.cat([self._direction(x, layer, ""), flip(self._direction(flip(x), layer, "_reverse"))], -1)
        return x * valid.unsqueeze(-1).to(x.dtype)

    def _direction(self, x: Tensor, layer: int, suffix: str) -> Tensor:
        lstm = self.lstm
        weights = [getattr(lstm, f"{w}_l{layer}{suffix}") for w in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")]
        if x.device.type == "cpu" and torch.is_autocast_enabled("cpu") and not _CPU_LOW_PRECISION_LSTM:
            with torch.autocast("cpu", enabled=False):
                return self._direction(x.float(), layer, suffix)
        zeros = x.new_zeros(1, x.shape[0], lstm.hidden_size)
        return torch.lstm(x, (zeros, zeros), weights, True, 1, 0.0, self.training, False, True)[0]


class ActionDecoder(nn.Module):
    """Predicts joints step by step from an initial state given by the pooled CMT output.

    The recurrence is ``self.lstm``'s (same weights, same gate order), written out per
    step: on CPU a one-step ``nn.LSTM`` call costs about twice the written-out cell (one
    matmul per layer plus elementwise work), as the fused kernel is set up anew for every
    call (docs/history/benchmarks-2026-12.md).
    """

    # Training differentiates the recurrence with crossllm/action/bptt.py (a hand-written
    # backward: a quarter faster at batch 16 on CPU, even at 64; docs/history/benchmarks-2026-12.md). False:
    # autograd through the loop below, the reference that it is tested against; autocast
    # always takes the loop (its casts).
    bptt: bool = True
    # Rows stop at their own length (``forward``'s ``lengths``). False: every row runs the
    # batch's longest, as before; the reference, and ``benchmarks/step_ab.py``'s A.
    by_length: bool = True

    def __init__(self, context_size: int, vision_dim: int, joint_dim: int, hidden: int = 256, layers: int = 2):
        super().__init__()
        self.layers, self.hidden = layers, hidden
        self.init_state = nn.Linear(context_size, layers * 2 * hidden)
        self.lstm = nn.LSTM(vision_dim + joint_dim, hidden, num_layers=layers, batch_first=True)
        self.out = nn.Linear(hidden, joint_dim)

    def forward(self, context: Tensor, first_joints: Tensor, vision: Tensor, steps: int,
                lengths: Tensor | None = None) -> Tensor:
        """(B, steps, J): the joints at time 1..steps, each fed back as the next input.
        ``lengths`` (B,): the steps each row needs (its action's length - 1); a row stops
        there and its later outputs are zero. Nothing reads them (the joint loss and
        ``act`` are masked to the length), and the recurrence is causal, so the other
        outputs are those of running every row to ``steps``."""
        b = context.shape[0]
        active, order = (b,) * steps, None
        if lengths is not None and self.by_length:
            # the one host read per call: the loop's row counts must be known before it runs
            counts = torch.bincount(lengths.clamp(max=steps).cpu(), minlength=steps + 1).tolist()
            active = tuple(accumulate(reversed(counts[1:])))[::-1]  # rows with more than t steps
            if active and active[-1] < b:  # longest first: the running rows are a prefix
                order = torch.argsort(lengths.to(context.device), descending=True, stable=True)
                context, first_joints, vision = context[order], first_joints[order], vision[order]
        state = self.init_state(context).view(b, self.layers, 2, self.hidden)
        lstm = self.lstm
        weights = [torch.cat([getattr(lstm, f"weight_ih_l{k}"), getattr(lstm, f"weight_hh_l{k}")], 1)
                   for k in range(self.layers)]
        biases = [getattr(lstm, f"bias_ih_l{k}") + getattr(lstm, f"bias_hh_l{k}") for k in range(self.layers)]
        if self.bptt and torch.is_grad_enabled() and not torch.is_autocast_enabled(context.device.type):
            out = DecoderRecurrence.apply(state[:, :, 0], state[:, :, 1], first_joints, vision, self.out.weight,
                                          self.out.bias, active, *weights, *biases)
        else:
            out = self._loop(state, first_joints, vision, active, weights, biases)
        if order is None:
            return out
        return out[torch.argsort(order)]

    def _loop(self, state: Tensor, joints: Tensor, vision: Tensor, active: tuple[int, ...],
              weights: list[Tensor], biases: list[Tensor]) -> Tensor:
        h, c = list(state[:, :, 0].unbind(1)), list(state[:, :, 1].unbind(1))
        b = state.shape[0]
        outputs = []
        for t, n in enumerate(active):  # no host syncs: the loop and its rows are known
            x = torch.cat([vision[:n, t], joints[:n]], -1)
            for k in range(self.layers):
                i, f, g, o = F.linear(torch.cat([x, h[k][:n]], -1), weights[k], biases[k]).chunk(4, -1)
                c[k] = torch.sigmoid(f) * c[k][:n] + torch.sigmoid(i) * torch.tanh(g)
                h[k] = x = torch.sigmoid(o) * torch.tanh(c[k])
            joints = torch.tanh(self.out(x))
            outputs.append(F.pad(joints, (0, 0, 0, b - n)))
        return torch.stack(outputs, dim=1)
