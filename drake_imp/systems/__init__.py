"""One LeafSystem per file; each file's math lives in pure functions (drake_imp.control_math)."""
