"""crossllm: give a frozen pretrained LLM robot-action abilities through a crossmodal transformer."""
__version__ = "0.1.0"

from .action import ActionBatch, ActionDecoder, ActionEncoder
from .adapters import ADAPTERS, SplitAdapter, adapter_for, register_adapter
from .cmt import CrossmodalTransformer
from .config import CMTConfig, ActionConfig, ModelConfig, RunConfig, load_config
from .errors import CheckpointError, ConfigError, CrossLLMError, ModelLoadError
from .modeling import CrossModel

__all__ = ["CrossModel", "CrossmodalTransformer", "ActionEncoder", "ActionDecoder", "ActionBatch",
           "SplitAdapter", "ADAPTERS", "adapter_for", "register_adapter", "ModelConfig", "CMTConfig",
           "ActionConfig", "RunConfig", "load_config", "CrossLLMError", "ConfigError", "ModelLoadError",
           "CheckpointError", "__version__"]
