"""The action decoder's hand-written backpropagation through time (crossllm/action/bptt.py)."""
import pytest
import torch

from crossllm.action.lstm import ActionDecoder
from crossllm.action.bptt import DecoderRecurrence
from crossllm.tasks.base import masked_mse


@pytest.mark.parametrize("layers,active", [(1, (3,) * 5), (2, (3,) * 5), (3, (3,) * 5), (2, (3, 3, 2, 1, 1))])
def test_decoder_recurrence_passes_gradcheck(layers, active):
    """Float64 finite differences for every input: initial states, first joints, vision
    (longer than the steps run), output layer, and each layer's weights and biases; with
    every row running every step, and with rows stopping one after another."""
    torch.manual_seed(layers)
    b, h, v, j, steps = 3, 4, 3, 2, len(active)
    leaf = lambda *s: torch.randn(*s, dtype=torch.float64, requires_grad=True)  # noqa: E731
    weights = [leaf(4 * h, (v + j if k == 0 else h) + h) for k in range(layers)]
    biases = [leaf(4 * h) for _ in range(layers)]
    args = (leaf(b, layers, h), leaf(b, layers, h), leaf(b, j), leaf(b, steps + 2, v), leaf(j, h), leaf(j))
    fn = lambda h0, c0, fj, vis, wo, bo, *p: DecoderRecurrence.apply(h0, c0, fj, vis, wo, bo, active, *p)  # noqa: E731
    assert torch.autograd.gradcheck(fn, (*args, *weights, *biases))


def _run(dec, bptt, ctx, first, vision, steps, target, lengths=None, by_length=True):
    dec.bptt, dec.by_length = bptt, by_length
    for t in (ctx, first, vision):
        t.grad = None
    dec.zero_grad()
    y = dec(ctx, first, vision, steps, lengths)
    if lengths is None:
        torch.nn.functional.mse_loss(y, target).backward()
    else:  # the joint loss's mask: a row's steps after its length count nothing
        masked_mse(y, target, torch.arange(steps)[None] < lengths[:, None]).backward()
    return [y.detach(), ctx.grad, first.grad, vision.grad] + [p.grad for p in dec.parameters()]


def test_decoder_bptt_equals_autograd_through_the_loop():
    """The shipped sizes' shape (2 layers, fp32), smaller: same output, same gradients."""
    torch.manual_seed(0)
    dec = ActionDecoder(24, 6, 4, 32, 2)
    ctx, first = torch.randn(8, 24, requires_grad=True), torch.randn(8, 4).tanh().requires_grad_()
    vision, target = torch.randn(8, 21, 6, requires_grad=True), torch.randn(8, 20, 4).tanh()
    ref = _run(dec, False, ctx, first, vision, 20, target)
    new = _run(dec, True, ctx, first, vision, 20, target)
    torch.testing.assert_close(new[0], ref[0], atol=1e-6, rtol=0)
    for a, b in zip(ref[1:], new[1:]):
        torch.testing.assert_close(b, a, atol=1e-6, rtol=1e-5)
    assert vision.grad[:, 20].abs().max() == 0  # the step no output reads
    dec.bptt = True
    with torch.no_grad():  # inference runs the loop; same numbers
        torch.testing.assert_close(dec(ctx, first, vision, 20), ref[0], atol=1e-6, rtol=0)


@pytest.mark.parametrize("bptt", [True, False])
def test_rows_stopping_at_their_length_change_nothing_read(bptt):
    """Rows of unequal lengths, in no order: each row's outputs within its length, and every
    gradient of the masked joint loss, equal those of running all rows to the longest; the
    outputs after a row's length are zero (by_length=False computes them, the reference)."""
    torch.manual_seed(1)
    dec = ActionDecoder(24, 6, 4, 32, 2)
    ctx, first = torch.randn(6, 24, requires_grad=True), torch.randn(6, 4).tanh().requires_grad_()
    vision, target = torch.randn(6, 12, 6, requires_grad=True), torch.randn(6, 11, 4).tanh()
    lengths = torch.tensor([4, 11, 7, 11, 1, 7])
    ref = _run(dec, bptt, ctx, first, vision, 11, target, lengths, by_length=False)
    new = _run(dec, bptt, ctx, first, vision, 11, target, lengths)
    valid = torch.arange(11)[None] < lengths[:, None]
    torch.testing.assert_close(new[0][valid], ref[0][valid], atol=1e-6, rtol=0)
    assert new[0][~valid].abs().max() == 0 and ref[0][~valid].abs().min() > 0
    for a, b in zip(ref[1:], new[1:]):
        torch.testing.assert_close(b, a, atol=1e-6, rtol=1e-5)
    if bptt:  # and the hand-written backward equals autograd's with rows stopping too
        loop = _run(dec, False, ctx, first, vision, 11, target, lengths)
        for a, b in zip(loop, new):
            torch.testing.assert_close(b, a, atol=1e-6, rtol=1e-5)
    dec.by_length = True
