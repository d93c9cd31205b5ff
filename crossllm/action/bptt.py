"""Backpropagation through time for the action decoder's written-out LSTM recurrence.

Autograd differentiates the decoder step by step, so each of its 84 steps computed its own
weight gradient: a product with only the batch (16-64 rows) as its inner dimension, which
runs at a fraction of the matmul rate on a CPU, plus a dozen small elementwise nodes per
cell. Here the forward pass keeps every step's inputs and gate activations; the backward
pass runs only the input-gradient chain sequentially and then forms each weight gradient as
one product over all steps and rows. The gate derivatives that need no incoming gradient
are computed for all steps at once before the loop. The result equals autograd's up to the
order of floating-point sums (tests/test_cache.py, tests/test_action_bptt.py).

Rows come sorted by length, longest first, and step t runs only the ``active[t]`` rows that
still have a step to predict: a prefix of the batch, so every slice below is contiguous. The
per-step buffers are packed (step t's rows at ``offsets[t]``), as in a ``PackedSequence``,
so the weight-gradient products see only rows that ran.
"""
from __future__ import annotations

from itertools import accumulate

import torch
from torch import Tensor


class DecoderRecurrence(torch.autograd.Function):
    """``apply(h0, c0, first_joints, vision, out_weight, out_bias, active, *weights, *biases)``.

    ``h0``/``c0``: (B, layers, H). Layer k's gates are ``[x, h_k] @ weights[k].T + biases[k]``,
    PyTorch's gate order (i, f, g, o); layer 0's x is [vision_t, joints_{t-1}], layer k's the
    h of layer k-1. Joints are ``tanh(h_top @ out_weight.T + out_bias)`` and are fed back.
    ``active``: per step, how many of the first rows run it (non-increasing, at most B).
    Returns (B, steps, J), zero where a row does not run.
    """

    @staticmethod
    def forward(ctx, h0: Tensor, c0: Tensor, first_joints: Tensor, vision: Tensor, out_weight: Tensor,
                out_bias: Tensor, active: tuple[int, ...], *params: Tensor) -> Tensor:
        layers = len(params) // 2
        weights, biases = params[:layers], params[layers:]
        b, hidden = h0.shape[0], h0.shape[-1]
        v, j = vision.shape[-1], first_joints.shape[-1]
        offsets = [0, *accumulate(active)]
        total = offsets[-1]
        h, c = list(h0.unbind(1)), list(c0.unbind(1))
        # per layer, packed: the step inputs [x, h_prev], the gate activations, c_t and tanh(c_t)
        inputs = [h0.new_empty(total, w.shape[1]) for w in weights]
        gates = [h0.new_empty(total, 4, hidden) for _ in weights]
        cells = [h0.new_empty(total, hidden) for _ in weights]
        tanh_cells = [h0.new_empty(total, hidden) for _ in weights]
        joints_out = h0.new_empty(total, j)
        joints = first_joints
        for t, n in enumerate(active):
            rows = slice(offsets[t], offsets[t + 1])
            for k in range(layers):
                step_in, width = inputs[k][rows], weights[k].shape[1] - hidden  # x's width
                if k == 0:
                    step_in[:, :v], step_in[:, v:width] = vision[:n, t], joints[:n]
                else:
                    step_in[:, :width] = h[k - 1]
                step_in[:, width:] = h[k][:n]
                a = gates[k][rows]
                torch.addmm(biases[k], step_in, weights[k].t(), out=a.view(n, 4 * hidden))
                torch.sigmoid_(a[:, :2])
                torch.tanh_(a[:, 2])
                torch.sigmoid_(a[:, 3])
                c[k] = torch.addcmul(a[:, 1] * c[k][:n], a[:, 0], a[:, 2], out=cells[k][rows])
                h[k] = a[:, 3] * torch.tanh(c[k], out=tanh_cells[k][rows])
            joints = torch.tanh(torch.addmm(out_bias, h[-1], out_weight.t()), out=joints_out[rows])
        ctx.save_for_backward(h0, c0, out_weight, joints_out, *weights, *inputs, *gates, *cells, *tanh_cells)
        ctx.layers, ctx.active, ctx.offsets, ctx.vision_steps, ctx.widths = layers, active, offsets, vision.shape[1], (v, j)
        ctx.places = _places(active, b, h0.device)  # an index, not autograd's: kept on ctx
        grid = h0.new_zeros(len(active) * b, j).index_copy_(0, ctx.places, joints_out)
        return grid.view(len(active), b, j).transpose(0, 1)

    @staticmethod
    def backward(ctx, grad: Tensor):
        layers, active, offsets, (v, j) = ctx.layers, ctx.active, ctx.offsets, ctx.widths
        h0, c0, out_weight, joints_out, *rest = ctx.saved_tensors
        weights, inputs, gates, cells, tanh_cells = (rest[i * layers:(i + 1) * layers] for i in range(5))
        b, hidden = h0.shape[0], h0.shape[-1]
        grad = grad.transpose(0, 1).reshape(len(active) * b, j).index_select(0, ctx.places)
        # what each step's backward multiplies the incoming gradients with, for all steps at once
        scale_joints = 1 - joints_out.square()
        scale_gates, scale_cell = [], []
        for k in range(layers):
            i, f, g, o = gates[k].unbind(1)
            tc = tanh_cells[k]
            prev = torch.cat([c0[:, k], cells[k]]).index_select(0, _previous(active, b, h0.device))  # c_{t-1}
            scale_gates.append(torch.stack([g * i * (1 - i), prev * f * (1 - f), i * (1 - g.square()),
                                            tc * o * (1 - o)], 1))
            scale_cell.append(o * (1 - tc.square()))
        d_gates = [torch.empty_like(g) for g in gates]
        d_pre_out = torch.empty_like(joints_out)
        d_vision = joints_out.new_zeros(b, ctx.vision_steps, v) if ctx.needs_input_grad[3] else None
        # rows that have not run yet, going backwards, keep zero gradients until their last step
        dh = [joints_out.new_zeros(b, hidden) for _ in range(layers)]
        dc = [joints_out.new_zeros(b, hidden) for _ in range(layers)]
        d_joints = joints_out.new_zeros(b, j)  # into joints_{t}, from step t+1's input
        for t in range(len(active) - 1, -1, -1):
            n, rows = active[t], slice(offsets[t], offsets[t + 1])
            dp = torch.mul(grad[rows] + d_joints[:n], scale_joints[rows], out=d_pre_out[rows])
            dh[-1][:n].addmm_(dp, out_weight)
            for k in range(layers - 1, -1, -1):
                dck = torch.addcmul(dc[k][:n], dh[k][:n], scale_cell[k][rows])
                dg = d_gates[k][rows]
                torch.mul(scale_gates[k][rows][:, :3], dck[:, None], out=dg[:, :3])
                torch.mul(scale_gates[k][rows][:, 3], dh[k][:n], out=dg[:, 3])
                torch.mul(dck, gates[k][rows][:, 1], out=dc[k][:n])
                d_in = dg.view(n, 4 * hidden) @ weights[k]
                width = weights[k].shape[1] - hidden
                dh[k][:n] = d_in[:, width:]
                if k:
                    dh[k - 1][:n] += d_in[:, :width]
                else:
                    d_joints[:n] = d_in[:, v:width]
                    if d_vision is not None:
                        d_vision[:n, t] = d_in[:, :v]
        d_weights = [d_gates[k].flatten(1).t() @ inputs[k] for k in range(layers)]
        d_biases = [d_gates[k].sum(0).flatten() for k in range(layers)]
        # the top layer's h_t, as the output layer saw it: o_t * tanh(c_t)
        top = gates[-1][:, 3] * tanh_cells[-1]
        d_out_weight = d_pre_out.t() @ top
        return (torch.stack(dh, 1), torch.stack(dc, 1), d_joints, d_vision, d_out_weight, d_pre_out.sum(0),
                None, *d_weights, *d_biases)


def _places(active: tuple[int, ...], b: int, device) -> Tensor:
    """Each packed row's place in the (steps x B) time-major grid."""
    return torch.cat([torch.arange(n, device=device) + t * b for t, n in enumerate(active)])


def _previous(active: tuple[int, ...], b: int, device) -> Tensor:
    """Each packed row's c_{t-1} in ``cat([c0, packed cells])``: c0's row at t = 0, else the
    same row's packed place one step earlier."""
    starts = [0] + [b + o for o in accumulate(active[:-1], initial=0)][:-1]
    return torch.cat([torch.arange(n, device=device) + s for s, n in zip(starts, active)])
