"""TensorBoard event files of a sweep, beside its metrics.npz: one run directory per
configuration x seed, every metric under its namespaced key (`charts/success_rate`,
`losses/approx_kl`, ...) at the step `charts/env_steps`.

    tensorboard --logdir runs/x/tensorboard

Runs are `<out>/tensorboard/<configuration label>/seed_<seed>` (the label names the swept values,
as in curves.png). Each session of a sweep writes its own event file (named by the chunk it starts
from); a resumed one opens its writers with `purge_step` at the first step it is about to write, so
TensorBoard drops anything an interrupted session had logged past its last checkpoint.
Non-finite values (an update in which no episode finished has NaN episode statistics) are skipped.
"""

from __future__ import annotations

import pathlib

import numpy as np
from tensorboardX import SummaryWriter

STEP_KEY = "charts/env_steps"


def run_dir(out: pathlib.Path, label: str, seed: int) -> pathlib.Path:
  """The event directory of one run."""
  return pathlib.Path(out) / "tensorboard" / label.replace(", ", ",").replace("/", "_") / f"seed_{seed}"


class SweepEventLog:
  """Writes the [C, S, U] metrics of each chunk of a sweep as scalars of C x S TensorBoard runs.

  Args:
    out: the sweep's output directory.
    labels: [C] configuration labels; seeds: [S] seeds.
    first_chunk: the chunk this session starts from (0, or the chunks done when resuming).
    purge_step: when resuming, the first env step to be written (earlier events are kept).
  """

  def __init__(self, out: pathlib.Path, labels: list[str], seeds: list[int], first_chunk: int = 0,
               purge_step: int | None = None):
    # The default file name has a 1 s timestamp: a session resumed within the second would
    # overwrite the last one's file without the suffix.
    self.writers = [[SummaryWriter(str(run_dir(out, label, seed)), purge_step=purge_step,
                                   flush_secs=3600, filename_suffix=f".chunk{first_chunk}")
                     for seed in seeds] for label in labels]

  def write(self, metrics: dict[str, np.ndarray]) -> None:
    """Logs one chunk: every [C, S, U] array of `metrics`, at the steps of `charts/env_steps`."""
    steps = np.asarray(metrics[STEP_KEY])
    for c, row in enumerate(self.writers):
      for s, writer in enumerate(row):
        for key, values in metrics.items():
          values = np.asarray(values)
          if values.shape != steps.shape or key == STEP_KEY:
            continue
          for step, value in zip(steps[c, s], values[c, s]):
            if np.isfinite(value):
              writer.add_scalar(key, float(value), int(step))
        writer.flush()

  def close(self) -> None:
    for row in self.writers:
      for writer in row:
        writer.close()
