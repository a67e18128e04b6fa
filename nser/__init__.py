"""nser: self-supervised neuro-analytic visual servoing of quadrotors (NSER-IBVS).

Importing the package sets the offline environment once (see :mod:`nser._offline`), so that no
job downloads weights, fonts or datasets whatever the user's shell holds.
"""

from nser._offline import ensure_offline

ensure_offline()

__version__ = "0.1.0"
__all__ = ["__version__"]
