"""Experiment builders behind the Hydra scripts in ``scripts/`` (configs in ``conf/``)."""
