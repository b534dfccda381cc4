# SLURM through hydra-submitit-launcher: one array job, one task per sweep point.
#   jaxcur-fig5 -m hydra/launcher=slurm hydra.launcher.partition=cpu \
#       agent.alpha=0.1,1,10
# Every key is a hydra.launcher.* override; the full list is SlurmQueueConf in
# hydra_plugins/hydra_submitit_launcher/config.py. cores=null uses every core SLURM gives the
# task (os.cpu_count() inside the allocation may report the whole node: set cores to
# cpus_per_task when the node is shared).
defaults:
  - submitit_slurm

partition: null          # e.g. cpu; null = the cluster's default partition
# account: my_account
# qos: normal
timeout_min: 120         # wall-clock limit per job, minutes
cpus_per_task: 8         # cores per job; pass cores=8 too so XLA uses exactly these
mem_gb: 16               # memory per node, GB
gpus_per_node: null      # e.g. 1 for a GPU jaxlib; null = none
nodes: 1
tasks_per_node: 1
array_parallelism: 64    # at most this many jobs of the array run at once
submitit_folder: ${hydra.sweep.dir}/.submitit/%j   # sbatch scripts and job logs
# setup: ["source .venv/bin/activate"]   # shell lines run before srun
# additional_parameters: {mail-type: END}
