#!/usr/bin/env python
"""Train FIT or the PETS baseline. ``python train.py --help`` lists every option."""

import sys

from fitjax.cli import main

if __name__ == "__main__":
    sys.exit(main())
