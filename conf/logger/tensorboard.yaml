# metrics.csv + TensorBoard event files in the run directory.
backend: tensorboard
