"""The filter: the mixed belief class × pose (`belief`), the numpy reference of a filter step (`update`), the
non-detection update (`negative`), the dispatch between the numpy reference and the compiled kernels
(`backend`), the estimators behind one base (`estimators/`: the paper's Gaussian mixture, the particle
filter). Imports `core`, `kernels` and `models` only; knows no sensors or CLI."""
