//! CANopen as data: frames, CiA 301 objects and CiA 402, as sans-IO state machines.
