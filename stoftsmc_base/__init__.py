"""What the daemon and the drive layer share: errors, the numba set-up, the config-schema helpers."""
