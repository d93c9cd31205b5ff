# UNTESTED on a GPU so far (needs one and the deepspeed package; docs/scaling.md). ZeRO stage 2
# partitions the optimizer state and the gradients: crossllm's are the inserted modules' only
# (the frozen LLM has neither), so on a frozen LLM it saves little memory; it is the
# cheapest DeepSpeed stage to check the wrapping with. DeepSpeed clips gradients itself:
# gradient_clipping below replaces train.grad_clip. benchmarks/gpu_row.py runs it on one GPU.
#   accelerate launch --config_file configs/accelerate/deepspeed-zero2.yaml -m crossllm train -c configs/smollm2-135m.yaml
compute_environment: LOCAL_MACHINE
distributed_type: DEEPSPEED
deepspeed_config:
  zero_stage: 2
  offload_optimizer_device: none
  offload_param_device: none
  gradient_accumulation_steps: 1
  gradient_clipping: 1.0
num_machines: 1
machine_rank: 0
num_processes: 2
mixed_precision: bf16
rdzv_backend: static
same_network: true
main_training_function: main
use_cpu: false
