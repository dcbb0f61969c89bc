"""Write the seed corpus fuzz/corpus/<harness>/ (deterministic; commit the result).

The harnesses decode their input with fuzz_common.h: one tag byte per value
(0: raw double follows, 1: nominal, 2: nominal * (1 + int8/64), 3: nominal +
int8 * 2^(e - 40)); running out of input means nominal values. The seeds are
the nominal call of every entry point, plus a few with one field replaced by a
raw NaN, inf, 1e300 or subnormal, and a few small perturbations.
"""

import struct
from pathlib import Path

HERE = Path(__file__).resolve().parent
RAW = [float("nan"), float("inf"), -float("inf"), 1e300, -1e300, 5e-324, 0.0, -1.0]


def raw(v: float) -> bytes:
    return b"\x00" + struct.pack("<d", v)


def nominal(count: int) -> bytes:
    return b"\x01" * count


def write(harness: str, name: str, data: bytes) -> None:
    folder = HERE / "corpus" / harness
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_bytes(data)


def main() -> None:
    # fuzz_hinf_step: xhat 6, u_prev 2, x_d 6, u_ff 2, p 4, Q 36, L 36, r, rho, tol,
    # nL (int), max_iter (int), P_warm 36, work fill byte
    write("fuzz_hinf_step", "nominal", b"")
    fields = {"xhat": 0, "u_ff": 14, "p": 16, "r": 92, "rho": 93}
    for fname, at in fields.items():
        for i, v in enumerate(RAW[:4]):
            write("fuzz_hinf_step", f"{fname}_raw{i}", nominal(at) + raw(v))
        write("fuzz_hinf_step", f"{fname}_small", nominal(at) + b"\x02\x10")
    write("fuzz_hinf_step", "work_nan", nominal(95) + b"\x00" * 2 + nominal(36) + b"\x03")
    # fuzz_filters: op byte (0 update, 1 predict, 2 step, 3 expm6, 4/5 dhkf, 6 expm8),
    # then settings p 4, W 36, Q 36, R 9, theta_bar, Ts, substeps, hold, then y 3, ...
    for op in range(7):
        write("fuzz_filters", f"op{op}_nominal", bytes([op]))
    y_at = 4 + 36 + 36 + 9 + 2  # doubles before y (the two ints are one tag byte each)
    for op in (0, 2, 4):
        for i, v in enumerate(RAW):
            write("fuzz_filters", f"op{op}_y_raw{i}", bytes([op]) + nominal(y_at + 2) + raw(v))
    for op in (1, 2, 5):
        write("fuzz_filters", f"op{op}_theta_big", bytes([op]) + nominal(85) + b"\x03\x7f\x30")
        write("fuzz_filters", f"op{op}_four_steps", bytes([op]) + nominal(y_at + 2 + 3 + 2 + 6 + 36)
              + b"\x03" + b"\x04" * 8)
    # fuzz_cables: motors 4, band 2, torque_limit (int), drum 3, xhat 6, p 4, u 2
    write("fuzz_cables", "nominal", b"")
    write("fuzz_cables", "tension_only", nominal(6) + b"\x00" + struct.pack("<i", 0))
    u_at = 4 + 2 + 1 + 3 + 6 + 4
    for i, (u1, u2) in enumerate(((0.0, -50.0), (300.0, 300.0), (1e200, -1e200),
                                  (0.0, 20.0))):
        write("fuzz_cables", f"u{i}", nominal(u_at) + raw(u1) + raw(u2))
    for fname, at in {"motors": 0, "band": 4, "drum": 7, "xhat": 10, "p": 16}.items():
        for i, v in enumerate(RAW[:4]):
            write("fuzz_cables", f"{fname}_raw{i}", nominal(at) + raw(v))
    # on the motor line, and 30 m/s across the cables (no tension meets the torque limit)
    write("fuzz_cables", "on_motor_line", nominal(12) + raw(3.0))
    write("fuzz_cables", "fast_cart", nominal(11) + raw(30.0))


if __name__ == "__main__":
    main()
