"""The simulated CiA 402 drive: node, SYNC clock, brakes, the drive process over a bus."""
