"""vsasfm: image-based visual servoing coupled with active structure from motion.

Reference implementation of Spica, Robuffo Giordano, Chaumette, "Coupling Visual
Servoing with Active Structure from Motion", ICRA 2014 (cited as [P] in docstrings).

Package layout follows the algorithm diagram:

- :mod:`vsasfm.features`    point features, interaction matrix, SfM form ([P] Eq. (1), (4))
- :mod:`vsasfm.estimation`  the active-SfM observer ([P] Eq. (2))
- :mod:`vsasfm.control`     second-order laws (9), (10), active term (8), switching (Sec. III-C)
- :mod:`vsasfm.robots`      robot kinematics: free-flying camera, Afma6 gantry
- :mod:`vsasfm.loop`        the object a user drops into a 1 kHz robot loop
- :mod:`vsasfm.sim`         multi-rate closed-loop simulator, sensing, scenarios
- :mod:`vsasfm.experiments` the paper's Sec. IV (cases 0-3, Fig. 1-5)
"""

__version__ = "0.1.0"
