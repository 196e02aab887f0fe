"""pyserial URL handlers: sim:// opens an emulated board exactly as /dev/ttyUSB0 opens a real one."""
