"""Material-point runs: laboratory tests on one point through the batched interface."""
