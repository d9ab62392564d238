"""csched.firmware_sim.pil: processor in the loop. The exported C header, compiled into a
reference firmware for a Cortex-M4F (QEMU mps2-an386), is the scheduler node of the SIL loop:
it receives STATE frames over CAN-over-serial (slcan, python-can's `interface="slcan"` on the
emulated UART's loopback socket), checks and decodes them with a codec cantools generated from
the DBC, runs `csched_policy_step` and answers with INDEX frames, counting what it rejects and
the instructions each control period costs.

    csched-sil models/cem.pt --backend pil --n 20

    firmware = build_firmware(artifact, "build/pil")        # firmware.elf and its sources
    with booted(firmware) as (board, boot):                 # QEMU by pid, stopped on any exit
        bus = can.Bus(interface="slcan", channel=board.bus.channel)

Names load on first use (lazy_loader, from the list in `__init__.pyi`), so a command's
argument check imports no torch, onnxruntime or numba.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach_stub(__name__, __file__)
