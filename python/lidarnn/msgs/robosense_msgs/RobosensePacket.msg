builtin_interfaces/Time stamp
uint8 is_difop
uint8[1500] data
uint32 size
