"""`identity-prior`: answers the pose prior itself, with no correspondences.

The floor every method must beat: its RR is the share of samples whose prior is already within the
RR threshold. At zero prior noise it scores RR = 1, which is how the runner's leak check is tested.
"""

from __future__ import annotations

import numpy as np

from i2pbench.method import Method, Prediction, SampleView


class IdentityPrior(Method):
    """Returns `prior` unchanged as the pose estimate."""

    name = "identity-prior"

    def predict(self, view: SampleView, prior: np.ndarray) -> Prediction:
        return Prediction(view.sample_id, np.zeros((0, 2), np.float32), np.zeros((0, 3), np.float32), T_cam_from_cloud=np.array(prior, np.float64))
