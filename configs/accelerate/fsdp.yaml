# UNTESTED (needs GPUs; see docs/scaling.md, "FSDP and DeepSpeed: untested"). FSDP2 sharding of the
# frozen LLM across GPUs, for base models too large to copy onto every GPU. Wrap the
# family's block class: T5Block (t5, mt5), LlamaDecoderLayer (llama, SmolLM2), Qwen2DecoderLayer,
# MistralDecoderLayer, GPT2Block, BartEncoderLayer,BartDecoderLayer (bart).
# Known gaps in crossllm today: the lower-stack cache and evaluation call the model outside
# the wrapped forward (set train.cache_lower=false), and checkpoints read full parameters.
#   accelerate launch --config_file configs/accelerate/fsdp.yaml -m crossllm train -c configs/smollm2-135m.yaml --set train.cache_lower=false
compute_environment: LOCAL_MACHINE
distributed_type: FSDP
fsdp_config:
  fsdp_version: 2  # FSDP2 allows frozen and trainable parameters in one wrapped unit
  fsdp_auto_wrap_policy: TRANSFORMER_BASED_WRAP
  fsdp_transformer_layer_cls_to_wrap: LlamaDecoderLayer
  fsdp_reshard_after_forward: true
  fsdp_offload_params: false
  fsdp_state_dict_type: FULL_STATE_DICT
  fsdp_cpu_ram_efficient_loading: false
  fsdp_activation_checkpointing: false  # use train.gradient_checkpointing (upper blocks only)
num_machines: 1
machine_rank: 0
num_processes: 2
mixed_precision: bf16
rdzv_backend: static
same_network: true
main_training_function: main
use_cpu: false
