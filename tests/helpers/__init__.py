"""What several test modules share: configs, the drive rig, the daemon runs, the contract suite (no tests here)."""
