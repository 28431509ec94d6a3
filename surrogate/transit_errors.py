"""Errors and warnings of the surrogates."""


class SurrogateError(ValueError):
    """Bad input to, or a bad file for, a surrogate (one clear line)."""


class ExtrapolationWarning(UserWarning):
    """A query lies outside the box the surrogate was trained on."""
