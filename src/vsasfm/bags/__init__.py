"""ROS bags in and out: a bag read as a sequence (``vsasfm estimate BAG``), a sequence or a
simulated run written as a rosbag2 bag (``vsasfm convert``, ``vsasfm record --format
rosbag2``). Needs the ``ros`` extra (``rosbags``). See ``docs/bags.md``.

Submodules: :mod:`~vsasfm.bags.joints` (joint states matched by name),
:mod:`~vsasfm.bags.reader` (a bag to the in-memory sequence), :mod:`~vsasfm.bags.writer`
(a sequence folder to a bag), :mod:`~vsasfm.bags.convert` (both ways; ``record``),
:mod:`~vsasfm.bags.cli` (the command-line options). Importing this package imports
nothing heavy (the command line's ``--help`` stays fast).
"""
