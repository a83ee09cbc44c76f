"""Run by test_train_ddp under torchrun: train, then write this rank's parameters and summary."""

import os
import sys

import torch

from monsterpp.cli import log_to_stderr
from monsterpp.train.recipes import build_config
from monsterpp.train.trainer import Trainer

if __name__ == "__main__":
    run_dir = sys.argv[1]
    trainer = Trainer(build_config("synthetic_rt", sys.argv[2:]), run_dir)
    with log_to_stderr("monsterpp.train", "monsterpp train: ", stream=sys.stdout):  # the trainer's progress lines
        result = trainer.fit()
    params = {k: v.detach().clone() for k, v in trainer.model.named_parameters()}
    seen = trainer.train_set  # which samples this rank drew in epoch 0 (the sampler's shard)
    trainer.sampler.set_epoch(0)
    trainer.sampler.set_start(0)
    torch.save({"params": params, "result": result, "shard": [i for i, _ in trainer.sampler], "n": len(seen)},
               os.path.join(run_dir, f"rank{trainer.rank}.pt"))
