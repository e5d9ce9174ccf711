"""TensorBoard curves of a training run (``TrainConfig.tensorboard``, on by default).

Every loss-history record is also written as scalars to ``<out_dir>/tensorboard/``
(``tensorboard_tags``: losses, learning rate, validation and training-split open-loop figures
when a validation split is set, throughput). A resumed run appends to the same directory with
``purge_step`` = the checkpoint's step + 1 (``tensorboard_writer``), so TensorBoard drops what a
killed run logged after its last checkpoint and shows one unbroken curve; a run from step 0
purges every earlier event. The writer touches no random state: the weights are those of a run
without it.
"""
from __future__ import annotations

import os
from pathlib import Path

TENSORBOARD_DIR = "tensorboard"


def tensorboard_path(out_dir: str | os.PathLike) -> Path:
    """The TensorBoard event directory of a run: ``<out_dir>/tensorboard``."""
    return Path(out_dir) / TENSORBOARD_DIR


def tensorboard_tags(record: dict) -> dict[str, float]:
    """TensorBoard scalar tags of one loss-history record (or log dict): ``loss/<term>`` (total,
    diffusion, attention), ``lr``, ``validation/<figure>`` and ``train_split/<figure>`` (open-loop
    figures of the validation and training splits), ``perf/samples_per_second``."""
    names = {"loss": "loss/total", "diffusion": "loss/diffusion", "attention": "loss/attention", "lr": "lr",
             "samples_per_second": "perf/samples_per_second"}
    out = {}
    for key, value in record.items():
        if key in names:
            out[names[key]] = float(value)
        elif key.startswith("val_"):
            out[f"validation/{key[len('val_'):]}"] = float(value)
        elif key.startswith("train_"):
            out[f"train_split/{key[len('train_'):]}"] = float(value)
    return out


def tensorboard_writer(out_dir: str | os.PathLike, start_step: int):
    """A ``SummaryWriter`` on ``<out_dir>/tensorboard/`` that purges every event after ``start_step``
    (the step training continues from; 0 for a run from scratch)."""
    # imported here: the tensorboard package (about 160 modules) is needed only by a run that writes
    # curves, not by every process that imports policies to load or evaluate a checkpoint
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(log_dir=str(tensorboard_path(out_dir)), purge_step=int(start_step) + 1)
