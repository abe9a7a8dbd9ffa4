"""Inter-process parts of the real-time pipeline: shared-memory blocks, the frame ring and the command mailbox.

Pixels cross processes once, through shared memory (:mod:`vsp.ipc.ring`); velocity commands go through a
latest-wins mailbox (:mod:`vsp.ipc.mailbox`). See docs/realtime.md.
"""
