"""placeholder"""
def open_daq_backend(spec, rig):
    raise NotImplementedError
