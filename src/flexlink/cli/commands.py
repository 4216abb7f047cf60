"""Imports every command module so that their commands are registered on the app."""

import flexlink.cli.catalog_commands
import flexlink.cli.experiment_commands
import flexlink.cli.plan_commands  # noqa: F401
import flexlink.cli.report_commands as _report_commands  # noqa: F401
import flexlink.cli.results_commands as _results_commands  # noqa: F401
import flexlink.cli.study_commands as _study_commands  # noqa: F401
from flexlink.cli import model_bench_commands, model_commands  # noqa: F401

__all__: list[str] = []
