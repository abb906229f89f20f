"""Sec. 3 of the paper: what a measurement budget samples and what it recovers.

:mod:`~uvbrdf.sampling.operators` (the sampling operators S: univariate, bivariate, isotropic,
optimal), :mod:`~uvbrdf.sampling.recover` (dictionary recovery, Eq. 3),
:mod:`~uvbrdf.sampling.priors` (recovery options that control extrapolation beyond the
dictionary's database), :mod:`~uvbrdf.sampling.loo` (the leave-one-out harness of Fig. 3),
:mod:`~uvbrdf.sampling.transfer` (a fixed dictionary scored on another database),
:mod:`~uvbrdf.sampling.analytic_fits` (the Cook-Torrance and bivariate baselines of Fig. 3),
:mod:`~uvbrdf.sampling.identify` (identifiability of analytic models, Sec. 3.1, Eqs. 1-2) and
:mod:`~uvbrdf.sampling.crb` (Cramer-Rao bounds for sample designs).
"""
