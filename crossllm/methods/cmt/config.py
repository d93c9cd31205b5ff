"""The ``model.cmt`` section, and the config of the ``cmt`` method (which reads it)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Optional

from ...configuration.schema import ModelConfig, check


@dataclass
class CMTConfig:
    """PTAE's crossmodal transformer (defaults as in PTAE/CrossT5)."""

    RETIRED_KEYS: ClassVar[tuple[str, ...]] = ("max_positions",)  # never read; in old checkpoints

    width: Optional[int] = None  # None: the LLM's hidden size
    layers: int = 1
    heads: int = 4
    ff: int = 1024
    dropout: float = 0.25
    residual_init: str = "zero"  # "zero": a fresh model is the unsplit LLM; "random": the paper's
    query_norm: bool = True  # the query reads the split's states through the LLM's next-block norm
    # write W·(x(action) − x(no action)) instead of W·x: with the at-rest input (translate's) the
    # LLM is exactly itself, and an action-independent offset (a soft prompt) cannot be learned
    null_baseline: bool = False
    activation: str = "relu"  # of the two input projections: relu (PTAE) or gelu (no dead units)

    def validate(self) -> None:
        check(self.layers >= 1, "cmt.layers must be >= 1")
        check(self.heads >= 1, "cmt.heads must be >= 1")
        check(self.ff >= 1, "cmt.ff must be >= 1")
        check(0.0 <= self.dropout < 1.0, f"cmt.dropout must be in [0, 1), got {self.dropout}")
        check(self.activation in ("relu", "gelu"), f"cmt.activation must be relu or gelu, got {self.activation!r}")
        check(self.residual_init in ("zero", "random"),
               f"cmt.residual_init must be 'zero' or 'random', got {self.residual_init!r}")
        if self.width is not None:
            check(self.width >= 1 and self.width % self.heads == 0,
                   f"cmt.width ({self.width}) must be a positive multiple of cmt.heads ({self.heads})")



@dataclass
class CMTModelConfig(ModelConfig):
    method: str = "cmt"
    cmt: CMTConfig = field(default_factory=CMTConfig)

    def validate(self) -> None:
        super().validate()
        self.cmt.validate()
