"""Plain NumPy peers of the engine: the one-seed replay (`replay`), draw for draw, and the
honest batched NumPy program (`numpy_batch`) the benchmark compares against; and the RLS
solve in exact rational arithmetic (`exact`) that precision is measured against."""
