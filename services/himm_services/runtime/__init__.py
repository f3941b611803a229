"""What every process of the stack runs on: the zenoh bus (:mod:`~himm_services.runtime.bus`),
settings from ``HIMM_*`` variables (:mod:`~himm_services.runtime.settings`), the process
lifecycle (:mod:`~himm_services.runtime.process`: logging, clean stop, status), a serial
line to a controller (:mod:`~himm_services.runtime.serial_link`), a grid snapshot fetched
in chunks (:mod:`~himm_services.runtime.snapshot_fetch`) and grid replicas kept from the
bus (:mod:`~himm_services.runtime.follow`, for the processes that watch maps).

May import: himm.wire, himm.mapping.
"""
