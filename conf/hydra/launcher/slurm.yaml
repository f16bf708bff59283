# @package hydra.launcher
# SLURM (hydra-submitit-launcher, `pip install -e '.[slurm]'`):
#   python -m deltacl -m hydra/launcher=slurm hydra.launcher.partition=<yours> ...
defaults:
  - submitit_slurm
timeout_min: 120
cpus_per_task: 2
mem_gb: 16
tasks_per_node: 1
nodes: 1
partition: null
array_parallelism: 64
