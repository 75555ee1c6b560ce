"""Runs for a viewer: every ``vsasfm run`` as one MCAP file for Foxglove
(:func:`vsasfm.viewer.mcap.export_mcap`; the ``viewer`` extra, ``foxglove-sdk``). See
``docs/viewing.md``. Importing this package imports nothing heavy."""
