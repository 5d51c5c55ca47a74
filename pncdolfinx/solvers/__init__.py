"""PETSc/SLEPc solvers: Bloch eigenproblems, harmonic solves, cavity eigenmodes."""
