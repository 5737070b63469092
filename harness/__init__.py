"""Harness: runs scenes, logs tests to MCAP, identifies, scores and diagnoses."""

from harness.data.experiment import Experiment, ExperimentError, Test, TruthRecord
from harness.data.mcap_io import MCAPFormatError, read_experiment, write_experiment
from harness.pipeline.run_job import RunResult, run
from harness.simulation.mujoco_tests import simulate_batch, simulate_experiment
from harness.studies.dataset import load_dataset

__all__ = ["Experiment", "ExperimentError", "MCAPFormatError", "RunResult", "Test",
           "TruthRecord", "load_dataset", "read_experiment", "run", "simulate_batch",
           "simulate_experiment", "write_experiment"]
