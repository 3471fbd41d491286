"""vsenvs: Gymnasium environments for active perception with a camera on a simulated arm.

Importing the package registers the environments listed in :data:`ENV_IDS`.
"""

from __future__ import annotations

__version__ = "0.1.0"

ENV_IDS: tuple[str, ...] = ()
