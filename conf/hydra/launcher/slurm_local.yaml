# @package hydra.launcher
# The SLURM launcher's local twin (submitit runs the jobs as local processes): try a
# cluster sweep on a workstation before submitting it.
defaults:
  - submitit_local
timeout_min: 60
cpus_per_task: 1
tasks_per_node: 1
nodes: 1
