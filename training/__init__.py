"""Training scripts: residual policies on top of the expert, and their evaluation."""
