"""The extended Kalman filter observer (observer.kind: ekf): settings and kernel inputs.

Placeholder: the settings model is filled in with the filter.
"""

from pydantic import BaseModel, ConfigDict


class EkfSettings(BaseModel):
    """Settings of the EKF observer (``observer.ekf``)."""

    model_config = ConfigDict(extra="forbid")
