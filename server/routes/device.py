"""The device: its profile (calibration), zeroing, and the read-only hardware check."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Request

from control_core.actuators.can.codec import MOTOR_TABLES
from server.build import request_errors
from server.deps import DeviceProfileDep, ServiceDep
from server.errors import WRITE, ConflictError, answers, require_writable
from server.jobs.hardware import HardwareService
from server.schemas.common import set_fields
from server.schemas.device import CheckBody, DeviceOut, DeviceProfileBody, ZeroBody

router = APIRouter(prefix="/api/device", tags=["device"])


def _hardware(request: Request) -> HardwareService:
    hardware: HardwareService = request.app.state.hardware
    return hardware


def _device(service: ServiceDep) -> dict[str, Any]:
    profile = service.device_profile()
    return {
        "profile": profile.to_dict(),
        "torque_capacity_nm": profile.torque_capacity_nm,
        "backend": service.default_backend,
        "models": {model: list(tables) for model, tables in MOTOR_TABLES.items()},
    }


@router.get("", response_model=DeviceOut)
def get_device(service: ServiceDep) -> dict[str, Any]:
    """The device profile, its torque capacity at the joint, the models and firmware tables."""
    return _device(service)


@router.put("", response_model=DeviceOut, responses=answers(*WRITE, 409, 503), dependencies=[Depends(require_writable)])
def put_device(body: DeviceProfileBody, service: ServiceDep, profiles: DeviceProfileDep) -> dict[str, Any]:
    """Change the profile (refused while a session runs: it uses the profile it started with)."""
    if service.busy:
        raise ConflictError("a session is running: change the profile when it has ended")
    with request_errors("body"):
        profile = service.device_profile().with_changes(**set_fields(body))
    profiles.save_device_profile(profile)
    return _device(service)


@router.post("/zero", responses=answers(*WRITE, 409, 503), dependencies=[Depends(require_writable)])
def zero(body: ZeroBody, request: Request) -> dict[str, Any]:
    """Zero the motor with the leg held at ``pose_rad`` (the motor is silent for about 1 s)."""
    return _hardware(request).zero(body.pose_rad)


@router.post("/check", status_code=202, responses=answers(*WRITE, 409, 503))
def start_check(body: CheckBody, request: Request) -> dict[str, Any]:
    """Start the read-only check: enable with zero torque, read for a few seconds, disable."""
    return _hardware(request).start_check(body.seconds)


@router.get("/check")
def check_status(request: Request) -> dict[str, Any]:
    """The check's latest readings (angle, velocity, temperature, error code) and state."""
    return _hardware(request).check_status()
