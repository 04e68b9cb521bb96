"""The GelSight Mini over UVC: decoding, the camera, discovery, the sensor."""
