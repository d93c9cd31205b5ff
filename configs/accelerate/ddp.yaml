# DDP on one machine with several GPUs (the tested path; on CPU the same code runs under
# torchrun, see docs/scaling.md). Each process holds a full copy of the frozen LLM and of the
# small trainable part; gradients of the trainable part are all-reduced.
#   accelerate launch --config_file configs/accelerate/ddp.yaml -m crossllm train -c configs/crosst5-small.yaml
# train.batch_size is the global batch; it must be a multiple of num_processes.
compute_environment: LOCAL_MACHINE
distributed_type: MULTI_GPU
num_machines: 1
machine_rank: 0
num_processes: 2  # GPUs on this machine; override with --num_processes
gpu_ids: all
mixed_precision: 'no'  # the trainer's own train.mixed_precision is passed to Accelerator
rdzv_backend: static
same_network: true
main_training_function: main
use_cpu: false
