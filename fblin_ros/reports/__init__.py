"""Reports the ``fblin`` command prints: they build controllers and plants with the builders of
:mod:`fblin_ros.params`, run ``sim.py`` and the analyses of ``laws/``, and format the result —
so ``laws/`` holds laws only and never imports upward."""
