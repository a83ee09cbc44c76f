"""Run by tests/jobs/test_shards.py under torchrun: several ``monsterpp`` commands in one 2-rank job (one process
group for all of them, so one start-up), then each command's exit status into ``STATUS.rank<R>.json``."""

import json
import sys

import torch.distributed as dist

from monsterpp import cli

if __name__ == "__main__":
    commands_file, status_file = sys.argv[1], sys.argv[2]
    dist.init_process_group("gloo")
    with open(commands_file) as f:
        commands = json.load(f)
    statuses = []
    for argv in commands:
        print(f"=== {argv[0]}", flush=True)
        statuses.append(cli.main(argv))
        sys.stdout.flush()
        dist.barrier()
    with open(f"{status_file}.rank{dist.get_rank()}.json", "w") as f:
        json.dump(statuses, f)
    dist.destroy_process_group()
