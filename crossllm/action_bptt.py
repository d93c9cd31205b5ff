"""Backpropagation through time for the action decoder's written-out LSTM recurrence.

Autograd differentiates the decoder step by step, so each of its 84 steps computed its own
weight gradient: a product with only the batch (16-64 rows) as its inner dimension, which
runs at a fraction of the matmul rate on a CPU, plus a dozen small elementwise nodes per
cell. Here the forward pass keeps every step's inputs and gate activations; the backward
pass runs only the input-gradient chain sequentially and then forms each weight gradient as
one product over all steps and rows. The gate derivatives that need no incoming gradient
are computed for all steps at once before the loop. The result equals autograd's up to the
order of floating-point sums (tests/test_cache.py, tests/test_action_bptt.py).
"""
from __future__ import annotations

import torch
from torch import Tensor


class DecoderRecurrence(torch.autograd.Function):
    """``apply(h0, c0, first_joints, vision, out_weight, out_bias, steps, *weights, *biases)``.

    ``h0``/``c0``: (B, layers, H). Layer k's gates are ``[x, h_k] @ weights[k].T + biases[k]``,
    PyTorch's gate order (i, f, g, o); layer 0's x is [vision_t, joints_{t-1}], layer k's the
    h of layer k-1. Joints are ``tanh(h_top @ out_weight.T + out_bias)`` and are fed back.
    Returns (B, steps, J).
    """

    @staticmethod
    def forward(ctx, h0: Tensor, c0: Tensor, first_joints: Tensor, vision: Tensor, out_weight: Tensor,
                out_bias: Tensor, steps: int, *params: Tensor) -> Tensor:
        layers = len(params) // 2
        weights, biases = params[:layers], params[layers:]
        b, hidden = h0.shape[0], h0.shape[-1]
        v, j = vision.shape[-1], first_joints.shape[-1]
        h, c = list(h0.unbind(1)), list(c0.unbind(1))
        # per layer: the step inputs [x, h_prev], the gate activations, c_t and tanh(c_t)
        inputs = [h0.new_empty(steps, b, w.shape[1]) for w in weights]
        gates = [h0.new_empty(steps, b, 4, hidden) for _ in weights]
        cells = [h0.new_empty(steps + 1, b, hidden) for _ in weights]
        tanh_cells = [h0.new_empty(steps, b, hidden) for _ in weights]
        joints_out = h0.new_empty(steps, b, j)
        for k in range(layers):
            cells[k][0] = c[k]
        joints = first_joints
        for t in range(steps):
            for k in range(layers):
                step_in, width = inputs[k][t], weights[k].shape[1] - hidden  # x's width
                if k == 0:
                    step_in[:, :v], step_in[:, v:width] = vision[:, t], joints
                else:
                    step_in[:, :width] = h[k - 1]
                step_in[:, width:] = h[k]
                a = gates[k][t]
                torch.addmm(biases[k], step_in, weights[k].t(), out=a.view(b, 4 * hidden))
                torch.sigmoid_(a[:, :2])
                torch.tanh_(a[:, 2])
                torch.sigmoid_(a[:, 3])
                c[k] = torch.addcmul(a[:, 1] * c[k], a[:, 0], a[:, 2], out=cells[k][t + 1])
                h[k] = a[:, 3] * torch.tanh(c[k], out=tanh_cells[k][t])
            joints = torch.tanh(torch.addmm(out_bias, h[-1], out_weight.t()), out=joints_out[t])
        ctx.save_for_backward(out_weight, joints_out, *weights, *inputs, *gates, *cells, *tanh_cells)
        ctx.layers, ctx.vision_steps, ctx.widths = layers, vision.shape[1], (v, j)
        return joints_out.transpose(0, 1)

    @staticmethod
    def backward(ctx, grad: Tensor):
        layers, (v, j) = ctx.layers, ctx.widths
        out_weight, joints_out, *rest = ctx.saved_tensors
        weights, inputs, gates, cells, tanh_cells = (rest[i * layers:(i + 1) * layers] for i in range(5))
        steps, b, _ = joints_out.shape
        hidden = cells[0].shape[-1]
        grad = grad.transpose(0, 1)
        # what each step's backward multiplies the incoming gradients with, for all steps at once
        scale_joints = 1 - joints_out.square()
        scale_gates, scale_cell = [], []
        for k in range(layers):
            i, f, g, o = gates[k].unbind(2)
            tc = tanh_cells[k]
            scale_gates.append(torch.stack([g * i * (1 - i), cells[k][:-1] * f * (1 - f), i * (1 - g.square()),
                                            tc * o * (1 - o)], 2))
            scale_cell.append(o * (1 - tc.square()))
        d_gates = [torch.empty_like(g) for g in gates]
        d_pre_out = torch.empty_like(joints_out)
        d_vision = joints_out.new_zeros(b, ctx.vision_steps, v) if ctx.needs_input_grad[3] else None
        dh = [joints_out.new_zeros(b, hidden) for _ in range(layers)]
        dc = [joints_out.new_zeros(b, hidden) for _ in range(layers)]
        d_joints = joints_out.new_zeros(b, j)  # into joints_{t}, from step t+1's input
        for t in range(steps - 1, -1, -1):
            dp = torch.mul(grad[t] + d_joints, scale_joints[t], out=d_pre_out[t])
            dh[-1] = torch.addmm(dh[-1], dp, out_weight)
            for k in range(layers - 1, -1, -1):
                dck = torch.addcmul(dc[k], dh[k], scale_cell[k][t])
                dg = d_gates[k][t]
                torch.mul(scale_gates[k][t][:, :3], dck[:, None], out=dg[:, :3])
                torch.mul(scale_gates[k][t][:, 3], dh[k], out=dg[:, 3])
                dc[k] = dck * gates[k][t][:, 1]
                d_in = dg.view(b, 4 * hidden) @ weights[k]
                width = weights[k].shape[1] - hidden
                dh[k] = d_in[:, width:]
                if k:
                    dh[k - 1] = dh[k - 1] + d_in[:, :width]
                else:
                    d_joints = d_in[:, v:width]
                    if d_vision is not None:
                        d_vision[:, t] = d_in[:, :v]
        flat = lambda x: x.flatten(0, 1)  # noqa: E731
        d_weights = [flat(d_gates[k]).flatten(1).t() @ flat(inputs[k]) for k in range(layers)]
        d_biases = [d_gates[k].sum((0, 1)).flatten() for k in range(layers)]
        # the top layer's h_t, as the output layer saw it: o_t * tanh(c_t)
        top = gates[-1][:, :, 3] * tanh_cells[-1]
        d_out_weight = flat(d_pre_out).t() @ flat(top)
        return (torch.stack(dh, 1), torch.stack(dc, 1), d_joints, d_vision, d_out_weight, d_pre_out.sum((0, 1)),
                None, *d_weights, *d_biases)
