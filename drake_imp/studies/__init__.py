"""Studies: engines (serial, Dask), study files and sweeps, the d_max search, study
figures."""
