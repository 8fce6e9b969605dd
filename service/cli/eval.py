"""``scanseg eval``: accuracy of every segmentation method against ground truth.

The suite, its runner and its tables are the harness's (:mod:`harness.eval_suite`); this module is
the command's entry point only.
"""

from __future__ import annotations

from harness.eval_suite import add_arguments, run

NAME = "eval"
HELP = (
    "accuracy of every segmentation method against ground truth (a tuning and a validation set "
    "of synthetic scenes); lines per scan and persistence on real captures"
)

__all__ = ["HELP", "NAME", "add_arguments", "run"]
