"""Guest side of the systemd test: log every EMCY frame on all CAN links, one line each.

Usage: python sniffer.py OUT. Lines: ``wall-clock-s link cob-id code``, code = the EMCY error
code (CiA 301: bytes 0-1, little endian); 0x8130 is a drive's heartbeat-consumer timeout.
"""

import sys
import time

import can

# Filtered in the kernel (ids 0x080-0x0FF only): the guest's CPU stays with the daemon and simdrive.
with can.Bus(interface="socketcan", channel="", can_filters=[{"can_id": 0x080, "can_mask": 0x780}]) as bus, \
         open(sys.argv[1], "a", buffering=1) as out:
    out.write(f"{time.time():.3f} - 0 sniffer-ready\n")
    while True:
        msg = bus.recv(1.0)
        if msg is not None and 0x080 < msg.arbitration_id < 0x100 and len(msg.data) >= 2:
            code = msg.data[0] | msg.data[1] << 8
            out.write(f"{msg.timestamp:.3f} {msg.channel} 0x{msg.arbitration_id:03X} 0x{code:04X}\n")
