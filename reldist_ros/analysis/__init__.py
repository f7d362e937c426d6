"""Recorded runs as a library: reading them, their metrics, their text and their figures.

- :mod:`reldist_ros.analysis.run`: a run bag read into time series (tip error, orientation,
  clearance, commands), :func:`~reldist_ros.analysis.run.read_run`;
- :mod:`reldist_ros.analysis.tracks`: a run's targets and obstacles, replayable at any time;
- :mod:`reldist_ros.analysis.metrics`: the scenario metrics of a read run (Figs. 8 and 10),
  whole run and by phase;
- :mod:`reldist_ros.analysis.motion`: the commanded joint motion of a run (accelerations,
  jerks, chatter) against the robot's limits (numpy only);
- :mod:`reldist_ros.analysis.text`: the readable text block of a run's metrics;
- :mod:`reldist_ros.analysis.scene`: the scene at one sample rendered by PyBullet (snapshot);
- :mod:`reldist_ros.analysis.plots`: the figures (matplotlib is imported there only);
- :mod:`reldist_ros.analysis.quiet`: silencing what C code (PyBullet) prints on stdout.

The ``report`` command (:mod:`reldist_ros.tools.report`) is their command line. analysis/
imports core/, bag/, sim/ and the input validation of nodes/ (:mod:`reldist_ros.nodes.inputs`),
never tools/ or bench/.
"""
