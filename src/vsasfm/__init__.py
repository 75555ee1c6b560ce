"""vsasfm: image-based visual servoing coupled with active structure from motion.

Reference implementation of Spica, Robuffo Giordano, Chaumette, "Coupling Visual
Servoing with Active Structure from Motion", ICRA 2014 (cited as [P] in docstrings).

Package layout follows the algorithm diagram:

- :mod:`vsasfm.core`        the compiled core: every formula of the 1 kHz step, once (numba)
- :mod:`vsasfm.features`    point features, interaction matrix, SfM form ([P] Eq. (1), (4))
- :mod:`vsasfm.estimation`  the active-SfM observer ([P] Eq. (2)), the standalone estimator
- :mod:`vsasfm.robots`      robot kinematics: free-flying camera, Afma6 gantry, URDF arms
- :mod:`vsasfm.control`     second-order laws (9), (10), active term (8), switching (Sec. III-C),
                            the velocity-level norm law
- :mod:`vsasfm.loop`        the object a user drops into a 1 kHz robot loop
- :mod:`vsasfm.vision`      rendering (MuJoCo) and dot tracking (OpenCV)
- :mod:`vsasfm.sim`         multi-rate closed-loop simulator: config, scene, sensing, plants,
                            engines, dispatcher
- :mod:`vsasfm.experiments` the paper's Sec. IV (cases 0-3, Fig. 1-5)
- :mod:`vsasfm.campaign`    Monte Carlo and parameter sweeps on Dask

Floors: each imports only the ones above it in this list (``tests/test_layering.py``).
"""

__version__ = "0.1.0"

#: Public names re-exported lazily (PEP 562), so ``import vsasfm`` stays light: the module
#: that defines each is imported on first access.
_LAZY = {"RunLogger": "vsasfm.experiments.logger", "ServoLoop": "vsasfm.loop"}


def __getattr__(name: str) -> object:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'vsasfm' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])
