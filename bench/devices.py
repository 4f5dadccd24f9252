"""Driver overhead per command over a pseudo-terminal, against raw pyserial on the same pty.

Measures, with the firmware emulators answering at once: a GRBL status query (``?``), a GRBL
line (``G90`` -> ``ok``), an SCPI query (``*OPC?``), an SCPI setting with its error check, and
the overhead of ``move_to`` beyond the emulator's own simulated motion time. The baseline is a
bare pyserial write + readline of the same exchange (no driver), so the ratio is what the
driver's parsing, logging and bookkeeping add. Goal (issue #4): under 2 ms per command.

Run: .venv/bin/python bench/devices.py
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import serial

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

N = 300


def per_call(fn, n: int = N) -> float:
    fn()
    samples = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t)
    return statistics.median(samples)


def main() -> None:
    from rig.light import ScpiLight
    from rig.turntable import GrblTurntable
    from sim.virtual_rig import VirtualRig
    from tests.rigs import sim_rig

    with tempfile.TemporaryDirectory() as tmp:
        config = sim_rig(Path(tmp), time_scale=1000.0)
        with VirtualRig(config):
            tt = GrblTurntable(config.turntable)
            tt.connect()
            led = ScpiLight(config.light)
            led.connect()
            rows = [
                ("GRBL status query ?", per_call(tt.status)),
                ("GRBL line G90 -> ok", per_call(lambda: tt.command("G90"))),
                ("SCPI query *OPC?", per_call(lambda: led.query("*OPC?"))),
                ("SCPI setting + SYST:ERR?", per_call(lambda: led.set_current(1, 0.1))),
            ]
            tt.close()
            led.close()
            raw_tt = serial.serial_for_url(config.turntable.port, timeout=1)
            time.sleep(0.05)
            raw_tt.reset_input_buffer()

            def raw_status() -> None:
                raw_tt.write(b"?")
                raw_tt.readline()

            raw_led = serial.serial_for_url(config.light.port, timeout=1)

            def raw_opc() -> None:
                raw_led.write(b"*OPC?\n")
                raw_led.readline()

            base = {"GRBL status query ?": per_call(raw_status),
                    "SCPI query *OPC?": per_call(raw_opc)}
            raw_tt.close()
            raw_led.close()

            tt = GrblTurntable(config.turntable)
            tt.connect()
            scale = config.simulation.time_scale
            overheads = []
            for i in range(40):
                target = (37.0 * (i + 1)) % 360
                current = tt.status().mpos[0]
                distance = (target - current) % 360
                motion = tt.motion.move_time_s(distance, config.turntable.feed_deg_min) / scale
                t = time.perf_counter()
                tt.move_to(target)
                overheads.append(time.perf_counter() - t - motion)
            tt.close()

    print(f"{'exchange':<28} {'driver ms':>10} {'raw pyserial ms':>16} {'ratio':>7}")
    for name, value in rows:
        b = base.get(name)
        print(f"{name:<28} {value * 1e3:>10.3f} "
              f"{(f'{b * 1e3:.3f}' if b else '-'):>16} {(f'{value / b:.2f}' if b else '-'):>7}")
    move = statistics.median(overheads)
    print(f"\nmove_to overhead beyond simulated motion (median of 40): {move * 1e3:.1f} ms "
          "(status polling every 20 ms: the wait for Idle, not per-command cost)")
    worst = max(v for _, v in rows)
    print(f"goal: under 2 ms per command -> worst exchange {worst * 1e3:.3f} ms "
          f"({'met' if worst < 0.002 else 'not met'})")


if __name__ == "__main__":
    main()
