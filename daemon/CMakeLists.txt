# aero2d and aero2ctl (daemon issue).
