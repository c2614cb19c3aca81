"""lockup-twin's hardware layer: drivers for the injectors (GRBL), the load cell
(DAQ) and the camera, the test protocol with its safety stops, and the emulated
devices that make the virtual rig."""
