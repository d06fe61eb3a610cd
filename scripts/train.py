"""Train CC-MotionGen: ``cc-motiongen train`` as a script under ``scripts/``.

A thin wrapper of ``cc-motiongen train``; every option is the command's::

    python scripts/train.py --data DIR|gs://bucket/prefix --out RUN [--config FILE] [--smoke]
                            [--resume [auto]] [--max-steps N] [--export-only]
"""

from __future__ import annotations

import sys

from cc_motiongen.cli import main

if __name__ == "__main__":
    sys.argv = [sys.argv[0], "train", *sys.argv[1:]]
    main()
