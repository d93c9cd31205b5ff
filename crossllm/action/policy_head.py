"""The execute policy: a whole trajectory from the command's frozen token states and the first frame.

An action-chunking transformer in the manner of ACT and SmolVLA's action expert: the
conditioning tokens are the command's tokens (the frozen LLM's states after a low block,
standardised, projected), a few tokens read linearly from the first frame's vision, one of
its joints and, where the input is an observed motion (describe, repeat action), one of the
CMT's pooled output. A small transformer encoder mixes them (the conjunction "the named
colour is where the scene shows it" needs command and scene in one attention), and one
learned query per output step reads the mixed tokens through a transformer decoder. Each
query gives that step's joints as the first joints plus a change; training regresses the
whole chunk (masked MSE).

Every size comes from the data: the LLM's width, the vision and joint widths, the horizon.
Nothing in here knows a colour, a verb or a scene position. A task may add auxiliary
classification heads on the mixed tokens' mean (:meth:`PolicyHead.add_auxiliary`), sized by
the labels it has; inference never reads them.

A label with one value per object in the scene (shape ``(k,)``: CLANT's colour at each cube
position) changes how the scene is read: a linear reader gives each object a class
distribution from the first frame, a pointer matches the command to those distributions
through one key map shared by every object, and the scene enters the head as one token, a
learned vector of the object pointed at: where it is, nothing of what it is. The label
``target`` (which object the action is done to) supervises the pointer. Why: read as one
flat vector, the scene teaches the head which position a colour word went with in training,
and a (colour, position) pair that no training command named fails (compositional split:
1 % action right). The pointer has no way to learn that prior: its key sees a colour, never
a position, and the reader learns from its own label only (its output is detached). The
trajectory decoder then reads the labels' concepts only, as a concept bottleneck model does:
the pointed object, the pose and each command-level label's predicted distribution (the
verb), not the mixed tokens, which still hold the colour word (:meth:`PolicyHead._concept_memory`).
"""
from __future__ import annotations

import zlib

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..errors import CheckpointError

AUXILIARY_PREFIX = "auxiliary."
# the label that says which of the scene's objects a sample's action is done to (shape (),
# one class per object): with a per-object label it supervises the object pointer
TARGET = "target"


class _AuxiliaryHead(nn.Module):
    """A linear classifier for a label of ``shape`` with ``classes`` values; ``spec`` keeps both
    in the checkpoint so that a loaded model can rebuild the head before its weights load."""

    def __init__(self, width: int, shape: tuple[int, ...], classes: int):
        super().__init__()
        self.shape, self.classes = tuple(shape), classes
        self.register_buffer("spec", torch.tensor([classes, *shape], dtype=torch.long))
        self.proj = nn.Linear(width, int(torch.Size(shape).numel()) * classes)

    def forward(self, pooled: Tensor) -> Tensor:
        return self.proj(pooled).view(len(pooled), *self.shape, self.classes)


class _ObjectPointer(nn.Module):
    """The scene as the one object the command names. A linear reader of the first frame's
    vision gives each of ``objects`` objects a distribution over ``classes`` (trained by the
    per-object label only: its output is detached here); one key map shared by every object
    turns each distribution into a key; the command's pooled tokens give the query; the
    softmax over objects weighs learned slot vectors, which say where the object is and
    nothing of what it is. ``spec`` keeps the sizes in the checkpoint, as :class:`_AuxiliaryHead`'s."""

    def __init__(self, vision_dim: int, width: int, objects: int, classes: int):
        super().__init__()
        self.shape, self.classes = (objects,), classes
        self.register_buffer("spec", torch.tensor([classes, objects], dtype=torch.long))
        self.reader = nn.Linear(max(vision_dim, 1), objects * classes)
        self.key = nn.Linear(classes, width)
        self.query = nn.Linear(width, width)
        self.slots = nn.Parameter(torch.randn(objects, width))

    def read(self, vision0: Tensor) -> Tensor:
        """(B, V) first-frame vision -> (B, objects, classes) logits of each object's class."""
        return self.reader(vision0).view(len(vision0), *self.shape, self.classes)

    def forward(self, vision0: Tensor, words: Tensor, mask: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """(B, V), words (B, L, width) with mask (B, L) (the command's tokens and the observed
        motion's, which name the object) -> (reader logits (B, objects, classes), pointer
        logits (B, objects), the pointed object's token (B, 1, width))."""
        logits = self.read(vision0)
        keys = self.key(torch.softmax(logits.detach().float(), -1).to(words.dtype))
        w = mask.unsqueeze(-1).to(words.dtype)
        query = self.query((words * w).sum(1) / w.sum(1).clamp(min=1))
        score = torch.einsum("bw,bkw->bk", query, keys) / keys.shape[-1] ** 0.5
        return logits, score, (torch.softmax(score, -1) @ self.slots)[:, None]


class PolicyHead(nn.Module):
    """``forward(command (B, L, H), command_mask (B, L), first_joints (B, J), vision0 (B, V),
    steps, context (B, C) | None, context_mask (B,) | None) -> (B, steps, J)`` joints in the
    data's normalised range."""

    def __init__(self, command_size: int, vision_dim: int, joint_dim: int, horizon: int, width: int = 128,
                 context_size: int = 0, heads: int = 4, layers: int = 2, scene_tokens: int = 8,
                 dropout: float = 0.0):
        super().__init__()
        self.horizon, self.joint_dim, self.scene_tokens, self.width = horizon, joint_dim, scene_tokens, width
        self.register_buffer("command_mean", torch.zeros(command_size))
        self.register_buffer("command_std", torch.ones(command_size))
        self.words = nn.Linear(command_size, width)
        self.scene = nn.Linear(max(vision_dim, 1), scene_tokens * width)
        self.pose = nn.Linear(joint_dim, width)
        self.context = nn.Linear(context_size, width) if context_size else None
        # which kind each conditioning token is (command, scene slot, pose, context): attention
        # needs to tell a word from a view of the scene, and the scene tokens from one another
        self.kind = nn.Parameter(torch.randn(3 + scene_tokens, width) * 0.02)
        self.positions = nn.Parameter(torch.randn(horizon - 1, width) * 0.02)
        layer = dict(d_model=width, nhead=heads, dim_feedforward=4 * width, dropout=dropout,
                     batch_first=True, norm_first=True, activation="gelu")
        self.encoder = nn.TransformerEncoder(nn.TransformerEncoderLayer(**layer), layers, enable_nested_tensor=False)
        self.decoder = nn.TransformerDecoder(nn.TransformerDecoderLayer(**layer), layers)
        self.norm = nn.LayerNorm(width)
        self.out = nn.Linear(width, joint_dim)
        nn.init.zeros_(self.out.weight)  # starts by holding the first pose
        nn.init.zeros_(self.out.bias)
        self.auxiliary = nn.ModuleDict()
        self.concepts = nn.ModuleDict()  # with the object pointer: the decoder's view of each label

    @torch.no_grad()
    def fit_command_statistics(self, states: Tensor, mask: Tensor) -> None:
        """Per-feature mean and spread of the training commands' token states. The LLM is
        frozen, so they never go stale; the tokens share most of their value, and Adam would
        otherwise spend hundreds of steps learning to subtract it."""
        tokens = states[mask.bool()].float()
        std = tokens.std(0) if len(tokens) > 1 else torch.ones_like(tokens[0])
        self.command_mean.copy_(tokens.mean(0))
        self.command_std.copy_(std.clamp(min=1e-3 * float(std.max()) + 1e-8))

    def add_auxiliary(self, name: str, shape: tuple[int, ...], classes: int) -> None:
        """A head for a label of ``shape`` per sample with ``classes`` values: ``()``, a classifier
        on the mixed tokens' mean; ``(k,)``, one value per object, the object pointer."""
        if name in self.auxiliary or (name == TARGET and self._pointer() is not None):
            return  # with a pointer, the pointer's logits are the target's
        if len(shape) == 1 and self._pointer() is not None:
            raise ValueError(f"auxiliary label {name!r}: the scene is read as objects by one per-object "
                             "label already; a task may give one label of shape (k,)")
        with torch.random.fork_rng(devices=[]):  # its first weights from its name: not from what ran before
            torch.manual_seed(zlib.crc32(name.encode()))
            if len(shape) == 1:  # one value per thing in the scene: the scene becomes object tokens
                head = _ObjectPointer(self.scene.in_features, self.width, shape[0], classes)
                self.scene = None  # the flat reading is what does not compose (module docstring)
                if TARGET in self.auxiliary:
                    del self.auxiliary[TARGET]
            else:
                head = _AuxiliaryHead(self.width, shape, classes)
            self.auxiliary[name] = head.to(self.out.weight.device)
        self._sync_concepts()

    def _sync_concepts(self) -> None:
        """With the object pointer, an embedding for each pooled label (:meth:`_concept_memory`)."""
        if self._pointer() is None:
            return
        for name, head in self.auxiliary.items():
            if isinstance(head, _AuxiliaryHead) and name not in self.concepts:
                with torch.random.fork_rng(devices=[]):
                    torch.manual_seed(zlib.crc32(b"concept." + name.encode()))
                    self.concepts[name] = nn.Linear(int(torch.Size(head.shape).numel()) * head.classes,
                                                    self.width).to(self.out.weight.device)

    def add_auxiliary_from_state(self, state: dict[str, Tensor], prefix: str) -> None:
        """Rebuild the auxiliary heads a saved state (keys under ``prefix``) holds."""
        head = prefix + AUXILIARY_PREFIX
        for key, spec in state.items():
            if key.startswith(head) and key.endswith(".spec"):
                classes, *shape = (int(v) for v in spec.tolist())  # both kinds: [classes, *shape]
                if len(shape) == 1 and key[:-len("spec")] + "proj.weight" in state:
                    raise CheckpointError(f"the policy head's label {key[len(head):-len('.spec')]!r} in this "
                                          "checkpoint is a pooled head, from before the scene was read as "
                                          "objects (the object pointer); train the model again")
                self.add_auxiliary(key[len(head):-len(".spec")], tuple(shape), classes)

    def _pointer(self) -> tuple[str, _ObjectPointer] | None:
        return next(((n, h) for n, h in self.auxiliary.items() if isinstance(h, _ObjectPointer)), None)

    def object_shape(self) -> tuple[int, int] | None:
        """(objects, classes) of the object pointer; None without one."""
        pointer = self._pointer()
        return None if pointer is None else (pointer[1].shape[0], pointer[1].classes)

    def read_objects(self, vision0: Tensor) -> Tensor:
        """(B, V) first-frame vision -> (B, objects, classes) logits of the pointer's reader."""
        return self._pointer()[1].read(vision0)

    def _scene(self, vision0: Tensor, words: Tensor, mask: Tensor) -> tuple[Tensor, dict[str, Tensor]]:
        """The scene tokens (B, S, width) and, with an object pointer, its logits and its reader's."""
        if (pointer := self._pointer()) is None:
            return self.scene(vision0).view(len(vision0), self.scene_tokens, self.width) + self.kind[1:-2], {}
        name, head = pointer
        logits, score, token = head(vision0, words, mask)
        return token + self.kind[1], {name: logits, TARGET: score}

    def memory(self, command: Tensor, command_mask: Tensor, first_joints: Tensor, vision0: Tensor,
               context: Tensor | None = None, context_mask: Tensor | None = None
               ) -> tuple[Tensor, Tensor, dict[str, Tensor], list[Tensor]]:
        """The mixed conditioning tokens, their mask, the object pointer's logits ({} without
        one), and the scene and pose tokens as they went in."""
        z = ((command.float() - self.command_mean) / self.command_std).to(self.words.weight.dtype)
        words = self.words(z) + self.kind[0]
        b = len(first_joints)
        tokens, mask = [words], [command_mask.bool()]
        if self.context is not None:
            if context is None:  # no observed motion in this batch: the token is masked out
                context, context_mask = words.new_zeros(b, self.context.in_features), None
            tokens.append((self.context(context.to(words.dtype)) + self.kind[-1])[:, None])
            seen = command_mask.new_zeros(b).bool() if context_mask is None else context_mask.bool()
            mask.append(seen[:, None])
        scene, read = self._scene(vision0.to(words.dtype), torch.cat(tokens, 1), torch.cat(mask, 1))
        given = [scene, (self.pose(first_joints.to(words.dtype)) + self.kind[-2])[:, None]]
        tokens += given
        mask.append(command_mask.new_ones(b, scene.shape[1] + 1).bool())
        mask = torch.cat(mask, 1)
        return self.encoder(torch.cat(tokens, 1), src_key_padding_mask=~mask), mask, read, given

    def _concept_memory(self, given: list[Tensor], logits: dict[str, Tensor]) -> Tensor:
        """What the decoder reads with the object pointer: the pointed object's token, the pose
        token, and one token per command-level label, its predicted distribution (detached:
        each head learns from its label) through that label's embedding. Why: the mixed tokens
        carry the command's words, and the decoder then ties a colour word to the positions
        training showed it at (compositional split: "push red" at a held-out position drew the
        push of the cube training showed red at, though the pointer had the right cube)."""
        concepts = [self.concepts[n](torch.softmax(logits[n].detach().float(), -1).flatten(1).to(given[0].dtype))
                    for n in self.concepts]
        return torch.cat([*given, torch.stack(concepts, 1)] if concepts else given, 1)

    def auxiliary_logits(self, memory: Tensor, mask: Tensor) -> dict[str, Tensor]:
        """``{name: (B, *shape, classes)}`` for each pooled head :meth:`add_auxiliary` made (the
        object reader's logits come from :meth:`memory`)."""
        heads = {n: h for n, h in self.auxiliary.items() if isinstance(h, _AuxiliaryHead)}
        if not heads:
            return {}
        w = mask.unsqueeze(-1).to(memory.dtype)
        pooled = (memory * w).sum(1) / w.sum(1)
        return {name: head(pooled) for name, head in heads.items()}

    def forward(self, command: Tensor, command_mask: Tensor, first_joints: Tensor, vision0: Tensor,
                steps: int | None = None, context: Tensor | None = None, context_mask: Tensor | None = None,
                return_auxiliary: bool = False):
        steps = self.horizon - 1 if steps is None else steps
        if steps > self.horizon - 1:
            raise ValueError(f"the policy head predicts {self.horizon - 1} steps after the first "
                             f"(model.action.horizon = {self.horizon}), {steps} were asked for")
        memory, mask, read, given = self.memory(command, command_mask, first_joints, vision0, context, context_mask)
        logits = {**self.auxiliary_logits(memory, mask), **read}
        queries = self.positions[:steps].expand(len(memory), -1, -1)
        if self._pointer() is not None:
            h = self.decoder(queries, self._concept_memory(given, logits))
        else:
            h = self.decoder(queries, memory, memory_key_padding_mask=~mask)
        joints = first_joints[:, None].to(h.dtype) + self.out(self.norm(h))
        if not self.training:  # no bound to saturate in training; the data's range at inference
            joints = joints.clamp(-1.0, 1.0)
        if return_auxiliary:
            return joints, logits
        return joints


def auxiliary_loss(logits: dict[str, Tensor], labels: dict[str, Tensor]) -> dict[str, Tensor]:
    """Cross-entropy of each auxiliary head that has a label in ``labels``."""
    out = {}
    for name in logits:
        if name in labels:
            target = labels[name].to(logits[name].device)
            if int(target.max()) >= logits[name].shape[-1]:
                raise ValueError(f"auxiliary label {name!r} has value {int(target.max())}, but its head was "
                                 f"built for {logits[name].shape[-1]} classes (the labels of the training data)")
            out[name] = F.cross_entropy(logits[name].flatten(0, -2).float(), target.flatten())
    return out
