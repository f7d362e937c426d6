"""The benchmark library under the command lines (issue #19).

One job a module:

* the push benchmark: schedule (paths, a case), cases (the seeded pushes), robot (the probe
  world), laws, loop (the one ideal loop), core_run (a case in core mode), clearance, oracle,
  metrics, tables, system_runs (cases as bags through the system), runner (the whole run);
* the trap benchmark: traps;
* Table I and the shipped robots' step times: table1, robot_steps, step_timing, floor;
* the sim <-> controller loop: loop_options, loop_measure, load, echo, loop_rounds,
  loop_tables, sections;
* running the executables: processes (one process), system (sim + controller + input +
  recorder).

The command lines in :mod:`reldist_ros.tools` only choose among them.
"""
