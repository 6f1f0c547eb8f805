"""Running a training for the command line and the Python API: the run directory, in-process and
processes-mode runs, separate learner, actor and router roles, watchers, and grids of runs."""
