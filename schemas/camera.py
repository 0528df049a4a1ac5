"""A cell's camera: its calibration (from markers), its empty-table image and its confidence threshold."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from schemas._types import CellName, StrictBool, StrictUnit, Unit

__all__ = ["CameraInfo", "CameraSettings"]


class CameraInfo(BaseModel):
    """What a cell knows of its camera (`GET /cells/{cell}/camera`, and the reply of calibration and background)."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "cell": "cell-1",
                    "calibrated": True,
                    "homography": [[0.41, 0.02, -31.5], [-0.01, 0.43, -22.0], [0.0, 0.0, 1.0]],
                    "workspace_corners": [[76.0, 52.1], [563.2, 60.4], [570.9, 431.7], [70.3, 425.0]],
                    "markers_found": [0, 1, 2, 3],
                    "residual": 0.21,
                    "background": True,
                    "background_size": [640, 480],
                    "min_confidence": 0.5,
                }
            ]
        },
    )

    cell: CellName
    calibrated: bool = Field(description="whether images of the cell go through a stored calibration")
    homography: list[list[float]] | None = Field(
        default=None, description="image -> workspace 3 x 3 matrix (None: the whole image is the workspace)"
    )
    workspace_corners: list[list[float]] | None = Field(
        default=None, description="image positions (pixels) of the workspace corners (0,0), (W,0), (W,H), (0,H)"
    )
    markers_found: list[int] | None = Field(default=None, description="marker ids the calibration was fitted to")
    residual: float | None = Field(default=None, ge=0, description="RMS marker corner misfit, workspace units")
    background: bool = Field(description="whether an empty-table image is stored")
    background_size: list[int] | None = Field(default=None, description="its width and height in pixels")
    min_confidence: Unit = Field(description="objects detected below this are doubtful: learning refuses them")


class CameraSettings(BaseModel):
    """`PUT /cells/{cell}/camera`: change the threshold or forget the calibration or the empty-table image."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"min_confidence": 0.6}]})

    min_confidence: StrictUnit | None = None
    clear_calibration: StrictBool = False
    clear_background: StrictBool = False
