"""USD input and output: the stage helper, the one UsdSkel writer, readers and writer nodes."""
