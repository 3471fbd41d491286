"""Train a stable-baselines3 agent on a vsenvs environment and report it against the baselines.

``python train.py`` runs the embedded default (PPO on vsenvs/PointDepth-v0, about 10 minutes on 2 cores);
``python train.py --help`` lists every option. See :mod:`agents.train`.
"""

import sys

from agents.train import main

if __name__ == "__main__":
    sys.exit(main())
