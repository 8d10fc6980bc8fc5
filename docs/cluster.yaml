# A Ray cluster for SALAS experiments (Ray's cluster launcher: `ray up docs/cluster.yaml`).
# AWS shown; the other providers (GCP, Azure, KubeRay) take the same setup_commands.
# Every node mounts one shared file system at /shared (EFS here): the pipeline writes its
# experiment folder there, and Tune trials on any node read the latent spaces and checkpoints.
cluster_name: salas

max_workers: 8
idle_timeout_minutes: 10

provider:
  type: aws
  region: us-west-2

auth:
  ssh_user: ubuntu

available_node_types:
  head:
    node_config:
      InstanceType: c7i.4xlarge          # 16 vCPUs: the driver, the searcher and 15 trials
    resources: {}
  cpu_worker:
    min_workers: 0
    max_workers: 8
    node_config:
      InstanceType: c7i.8xlarge          # 32 vCPUs: 32 TD3 trials at 1 CPU each
    resources: {}

head_node_type: head

file_mounts:
  /home/ubuntu/salas-ray: .               # this repository

setup_commands:
  - sudo apt-get update && sudo apt-get install -y nfs-common python3-venv
  - sudo mkdir -p /shared && (mountpoint -q /shared || sudo mount -t nfs4 fs-0123456789abcdef0.efs.us-west-2.amazonaws.com:/ /shared)
  - sudo chown ubuntu /shared
  - python3 -m venv ~/venv && ~/venv/bin/pip install -e ~/salas-ray

head_start_ray_commands:
  - ray stop
  - ~/venv/bin/ray start --head --port=6379 --dashboard-host=0.0.0.0 --metrics-export-port=8080 --autoscaling-config=~/ray_bootstrap_config.yaml

worker_start_ray_commands:
  - ray stop
  - ~/venv/bin/ray start --address=$RAY_HEAD_IP:6379 --metrics-export-port=8080
