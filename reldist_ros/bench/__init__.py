"""The benchmark library under the command lines (issue #19).

One job a module: the seeded push cases (cases, robot: the probe world), the control laws
(laws), the ideal loop (loop), clearance, the escape oracle (oracle), metrics and tables, the
system runs of cases (system_runs) and the push benchmark run (runner); the local-minimum traps
(traps). The command lines in :mod:`reldist_ros.tools` only choose among them.
"""
