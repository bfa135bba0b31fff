"""The CiA 301/402 drive master: frames, SDO set-up, SYNC/heartbeat/EMCY, the per-tick exchange."""
