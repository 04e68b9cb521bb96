"""The Robotiq 2F over Modbus RTU: pure codec, link, transport, calibration, driver."""
