"""Design optimization: abuttal filter, minimum width, genetic algorithm, checkpoints.

Pure NumPy/SciPy: importing this package loads no DOLFINx, gmsh or MPI.
"""

from pncdolfinx.optimize.checkpoint import (
    CheckpointError,
    EvaluationLog,
    design_key,
    load_checkpoint,
    resume,
    save_checkpoint,
)
from pncdolfinx.optimize.filters import (
    abuttal_filter,
    check_min_width,
    feasibility_penalty,
    min_width_pixels,
    min_width_violation,
)
from pncdolfinx.optimize.ga import GAOptions, GeneticAlgorithm, refine_genes, run_serial

__all__ = [
    "CheckpointError",
    "EvaluationLog",
    "GAOptions",
    "GeneticAlgorithm",
    "abuttal_filter",
    "check_min_width",
    "design_key",
    "feasibility_penalty",
    "load_checkpoint",
    "min_width_pixels",
    "min_width_violation",
    "refine_genes",
    "resume",
    "run_serial",
    "save_checkpoint",
]
