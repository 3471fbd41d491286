"""The environments: one module per family, each a thin subclass of :class:`vsenvs.envs.base.VisualServoEnv`."""
