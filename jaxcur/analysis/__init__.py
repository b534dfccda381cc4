"""Reading results: tables of a run and of a sweep, statistics over seeds, the paper's
figures, comparisons of runs, and the engine's benchmark."""
