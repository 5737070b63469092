"""Every tuned threshold of the harness, once, with its meaning and where it was measured.

One frozen dataclass per room (``pipeline``, ``diagnosis``, ``studies``); library functions
take the instance as a keyword argument defaulting to the module-level default, so a study can
change a threshold without editing code and without global state.
"""
