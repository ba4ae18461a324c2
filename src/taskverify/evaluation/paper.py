"""The paper's published numbers (Erkent, Shukla and Piater, IROS 2017), for side-by-side
tables. Table I: success F1; Table II: object position error (px) of the detector's box
centre (fRCNN) and with the regression network (fRCNN + R); Table III: orientation error
(rad); Section III-C: robot guidance trials."""

SUCCESS_F1 = {
    "insertion": {"learned": 0.722, "novel": 0.707, "all": 0.712},
    "toolbox": {"learned": 0.708, "novel": 0.643, "all": 0.700},
    "plier_strip": {"learned": 0.871, "novel": 0.671, "all": 0.772},
}
POSITION_ERROR_PX = {
    "insertion": {
        "learned": {"detector": 17.6, "regression": 14.6},
        "novel": {"detector": 20.9, "regression": 18.7},
        "all": {"detector": 18.5, "regression": 15.8},
    },
    "plier_strip": {
        "learned": {"detector": 16.3, "regression": 14.6},
        "novel": {"detector": 15.3, "regression": 14.7},
        "all": {"detector": 16.1, "regression": 14.7},
    },
}
ORIENTATION_ERROR_RAD = {
    "insertion": {"learned": 0.19, "novel": 0.23, "all": 0.22},
    "plier_strip": {"learned": 0.15, "novel": 0.16, "all": 0.15},
}
GUIDANCE = {  # condition -> (successes, trials)
    "insertion": {"same": (3, 3), "background": (2, 4), "novel": (4, 5)},
    "plier_strip": {"camera": (4, 6)},
}
