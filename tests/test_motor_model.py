"""The firmware's motor model (firmware/src/motor_model.c, hw=board) against hand-worked
numbers, compiled for the host with gcc and called through ctypes.

Constants of the hand calculation: k_t = 0.6 N·m/A, k_e = 0.6 V/(rad/s), R = 2 Ω, 12 V.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import pytest

SOURCE = Path(__file__).resolve().parent.parent / "firmware" / "src" / "motor_model.c"
GCC = shutil.which("gcc")
pytestmark = pytest.mark.skipif(GCC is None, reason="gcc not installed: cannot build the model")


class MotorModel(ctypes.Structure):
    _fields_ = [
        ("torque_constant_nm_per_a", ctypes.c_float),
        ("back_emf_v_per_radps", ctypes.c_float),
        ("resistance_ohm", ctypes.c_float),
        ("supply_v", ctypes.c_float),
        ("current_mode", ctypes.c_bool),
    ]


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    so = tmp_path_factory.mktemp("motor") / "motor_model.so"
    flags = ["-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC"]
    subprocess.run([GCC, *flags, "-o", str(so), str(SOURCE)], check=True, capture_output=True)
    lib = ctypes.CDLL(str(so))
    for name in ("motor_duty_from_torque", "motor_torque_from_duty"):
        fn = getattr(lib, name)
        fn.argtypes = [ctypes.POINTER(MotorModel), ctypes.c_float, ctypes.c_float]
        fn.restype = ctypes.c_float
    return lib


def model(current_mode: bool) -> MotorModel:
    return MotorModel(0.6, 0.6, 2.0, 12.0, current_mode)


@pytest.mark.parametrize(
    ("torque_nm", "speed_radps", "duty"),
    [
        (0.3, 0.0, 1.0 / 12.0),  # i = 0.5 A, V = R i = 1 V
        (0.3, 10.0, 7.0 / 12.0),  # + back-EMF 0.6 · 10 = 6 V → 7 V
        (-1.2, -5.0, -7.0 / 12.0),  # i = −2 A: −4 V, back-EMF −3 V
        (0.0, 10.0, 0.5),  # zero torque while rolling: the duty that cancels the EMF
        (3.0, 10.0, 1.0),  # 10 V + 6 V > 12 V: saturated
    ],
)
def test_voltage_mode_duty(lib, torque_nm, speed_radps, duty) -> None:
    m = model(False)
    got = lib.motor_duty_from_torque(ctypes.byref(m), torque_nm, speed_radps)
    assert got == pytest.approx(duty, rel=1e-6)


def test_voltage_mode_torque_back_and_what_saturation_leaves(lib) -> None:
    m = model(False)
    # full duty at 10 rad/s: (12 − 6) V / 2 Ω = 3 A → 1.8 N·m, not the 3 N·m asked for
    assert lib.motor_torque_from_duty(ctypes.byref(m), 1.0, 10.0) == pytest.approx(1.8)
    for tau, w in [(0.3, 0.0), (0.3, 10.0), (-1.2, -5.0), (0.7, -3.0)]:
        d = lib.motor_duty_from_torque(ctypes.byref(m), tau, w)
        assert lib.motor_torque_from_duty(ctypes.byref(m), d, w) == pytest.approx(tau, abs=1e-5)


@pytest.mark.parametrize(
    ("torque_nm", "duty"),
    [(0.3, 0.5 / 6.0), (-1.8, -0.5), (6.0, 1.0)],  # full scale = stall current 12/2 = 6 A
)
def test_current_mode_duty_ignores_speed(lib, torque_nm, duty) -> None:
    m = model(True)
    for w in (0.0, 20.0):
        got = lib.motor_duty_from_torque(ctypes.byref(m), torque_nm, w)
        assert got == pytest.approx(duty, rel=1e-6)
    assert lib.motor_torque_from_duty(ctypes.byref(m), 1.0, 5.0) == pytest.approx(3.6)
