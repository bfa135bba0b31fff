"""Drive protocols, the bus-load model and the simulated drive (no control law here)."""
