"""PTAE's action modules: a bidirectional LSTM encoder and an autoregressive LSTM decoder.

Joint and vision values are expected normalised to [-1, 1] (see crossllm.data.normalize);
the decoder ends in tanh for that reason.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence


@dataclass
class ActionBatch:
    """A padded batch of action inputs for one mode signal.

    ``features``: (B, T, V+J) the encoder input, vision then joints per step (PTAE's order).
    ``lengths``: (B,) valid steps. ``decoder_vision``: (B, T, V) the vision fed to the decoder
    at each step (PTAE feeds vision and predicts joints). ``first_joints``: (B, J) the joints
    the decoder starts from.
    """

    features: Tensor
    lengths: Tensor
    decoder_vision: Tensor
    first_joints: Tensor

    @property
    def mask(self) -> Tensor:
        steps = torch.arange(self.features.shape[1], device=self.features.device)
        return steps[None, :] < self.lengths[:, None]

    def to(self, device) -> "ActionBatch":
        return ActionBatch(*(t.to(device) for t in (self.features, self.lengths, self.decoder_vision,
                                                    self.first_joints)))

    def __len__(self) -> int:
        return self.features.shape[0]


class ActionEncoder(nn.Module):
    """Bidirectional LSTM over [vision ⊕ joints]; padded steps are skipped (packed sequences)."""

    def __init__(self, input_size: int, hidden: int = 256, layers: int = 2):
        super().__init__()
        self.lstm = nn.LSTM(input_size, hidden, num_layers=layers, batch_first=True, bidirectional=True)
        self.output_size = 2 * hidden

    def forward(self, features: Tensor, lengths: Tensor) -> Tensor:
        packed = pack_padded_sequence(features, lengths.cpu(), batch_first=True, enforce_sorted=False)
        out, _ = self.lstm(packed)
        out, _ = pad_packed_sequence(out, batch_first=True, total_length=features.shape[1])
        return out  # (B, T, 2H), zeros at padded steps


class ActionDecoder(nn.Module):
    """Predicts joints step by step from an initial state given by the pooled CMT output."""

    def __init__(self, context_size: int, vision_dim: int, joint_dim: int, hidden: int = 256, layers: int = 2):
        super().__init__()
        self.layers, self.hidden = layers, hidden
        self.init_state = nn.Linear(context_size, layers * 2 * hidden)
        self.lstm = nn.LSTM(vision_dim + joint_dim, hidden, num_layers=layers, batch_first=True)
        self.out = nn.Linear(hidden, joint_dim)

    def forward(self, context: Tensor, first_joints: Tensor, vision: Tensor, steps: int) -> Tensor:
        """(B, steps, J): the joints at time 1..steps, each fed back as the next input."""
        b = context.shape[0]
        state = self.init_state(context).view(b, self.layers, 2, self.hidden).permute(2, 1, 0, 3)
        h, c = state[0].contiguous(), state[1].contiguous()
        joints = first_joints
        outputs = []
        for t in range(steps):  # one fused multi-layer cell call per step, no host syncs
            x = torch.cat([vision[:, t], joints], dim=-1).unsqueeze(1)
            y, (h, c) = self.lstm(x, (h, c))
            joints = torch.tanh(self.out(y[:, 0]))
            outputs.append(joints)
        return torch.stack(outputs, dim=1)
