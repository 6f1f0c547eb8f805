"""The zenrl command line: training launches, separate learner and actor roles."""
