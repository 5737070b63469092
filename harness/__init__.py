"""Harness: runs scenes, logs tests to MCAP, identifies, scores and diagnoses."""

from .dataset import load_dataset
from .experiment import Experiment, ExperimentError, Test, TruthRecord
from .mcap_io import MCAPFormatError, read_experiment, write_experiment
from .pipeline import RunResult, run
from .simulate import simulate_batch, simulate_experiment

__all__ = ["Experiment", "ExperimentError", "MCAPFormatError", "RunResult", "Test",
           "TruthRecord", "load_dataset", "read_experiment", "run", "simulate_batch",
           "simulate_experiment", "write_experiment"]
