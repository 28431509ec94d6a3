"""Axisymmetric finite-element oracle for a neutrophil (Maxwell cell with cortical tension).

SI units throughout the public API; :mod:`oracle.units` is the one module that converts
to and from the dimensionless groups of Bathe et al. (2002).
"""

__version__ = "0.6.1"
