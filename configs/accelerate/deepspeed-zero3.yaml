# UNTESTED (needs GPUs and the deepspeed package; see docs/scaling.md). ZeRO stage 3
# partitions parameters (the frozen LLM included) across GPUs. ZeRO-3 gathers a module's
# parameters in a hook on that module, so the lower-stack cache's direct calls should work,
# but this has not been run. DeepSpeed clips gradients itself: gradient_clipping below
# replaces train.grad_clip.
#   accelerate launch --config_file configs/accelerate/deepspeed-zero3.yaml -m crossllm train -c configs/smollm2-135m.yaml
compute_environment: LOCAL_MACHINE
distributed_type: DEEPSPEED
deepspeed_config:
  zero_stage: 3
  zero3_init_flag: false  # the frozen LLM is loaded whole, then partitioned by prepare()
  zero3_save_16bit_model: false
  offload_optimizer_device: none
  offload_param_device: none  # "cpu" trades speed for GPU memory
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
