"""zenrl's benchmarks: scripts that measure an install (speed, learning quality, scaling, a long soak) and
write their tables under bench/. Each runs from the repository's root as a module, for example::

    python -m bench.quality --algos ppo --seeds 20

so that its imports of the others (``from bench.rlstats import iqm``) need no change to ``sys.path``.
bench/ is not part of the installed zenrl package: it needs a source tree, with zenrl installed from it.
"""
