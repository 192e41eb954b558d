# metrics.csv in the run directory (always written).
backend: csv
