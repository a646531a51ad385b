"""Moved to :mod:`planners.selector_training` (the selector's data set and training live beside the
selector); this module re-exports it so ``python -m benchmarks.svm_dataset [train]`` keeps working."""

from __future__ import annotations

from planners.selector_training import *  # noqa: F403 (the moved module's public names)
from planners.selector_training import main

if __name__ == "__main__":
    raise SystemExit(main())
