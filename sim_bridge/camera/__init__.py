"""The simulated payload camera: camera angles, rendered frames, MJPEG stream, image loop."""
