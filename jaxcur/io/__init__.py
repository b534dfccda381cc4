"""Results on disk: atomic files, the run store (markers, manifests, verification) and
provenance (meta.json)."""
