"""The systemd unit template ``stoftsmc install-systemd`` writes from (package data)."""
