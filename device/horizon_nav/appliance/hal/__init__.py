"""Hardware abstraction: one `Protocol` per kind of device (`base`), one module per backend
(`<kind>_<backend>.py`), a fake beside each real one for bus-level tests. Vendor libraries
(picamera2, depthai, smbus2, pyserial, gpiod) are imported inside their backend only, so this
package imports on any laptop and in CI."""
