"""Outside optimisers behind the ask/tell contract, each an optional extra imported lazily.

=====================  =====================================================  ===============
name                   what                                                   extra
=====================  =====================================================  ===============
``ng:<name>``          any optimiser of Nevergrad's registry (``NGOpt``,       ``[nevergrad]``
                       ``TwoPointsDE``, ``PSO``, ``TBPSA``, ``CMA``, ...)
``optuna:<sampler>``   an Optuna sampler: ``tpe``, ``cmaes``, ``random``       ``[optuna]``
``pyswarms``           pyswarms' GlobalBestPSO update with the paper's PSO-C   ``[pyswarms]``
                       constants, the outside reference of the PSO family
=====================  =====================================================  ===============

Every adapter asks a whole population at once, is seeded from ``seed`` alone (no global
random state is read or left changed) and works in the unit box ``[0, 1]^D``
(:class:`~optimizers.external.box.UnitBoxOptimizer`) where the outside library allows it.
"""
