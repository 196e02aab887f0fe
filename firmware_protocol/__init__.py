"""Modbus RTU wire protocol and register maps of the CB405 and PIC16F877 boards: pure, no I/O."""
