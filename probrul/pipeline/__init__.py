"""The stories a user runs, one module each; ``probrul.cli`` calls one function of one of them.

- ``calibrate``: a bearing's damage posterior, written or cached (cache key: config, data, code).
- ``fit``: one transfer task: FPT, inputs, calibrations, training, prediction, scores.
- ``grid``: tasks x variants x seeds (``probrul results``).
- ``phm2012``: the challenge protocol.
- ``diagnose``: model criticism of one record.
- ``fpt``, ``simulate``: the FPT report and simulated records.
- ``executor`` (with ``locks``): independent units of work (several calibrations) run once each, in
  this process or on a local or a site's Dask cluster.

Below this layer nothing orchestrates: ``reports`` writes, ``inference`` and ``models`` compute.
"""
