"""The robots' bodies in pymunk, moved in bulk: velocities in, pymunk's step, poses out.

pymunk.batch reads and writes a field of every body of a space in one C loop, into flat float
records in the space's body order (the static body's record comes last). Its functions allocate
a C struct and look up the C iterator on every call, which costs more than the loop for 50
bodies; `Bodies` makes the struct once and calls the same C iterator directly (pymunk is pinned
to 7.4, whose batch layout this is). The pose records land in an array of its own
(Buffer.set_float_buf; room for one more record than the bodies need, so pymunk never grows
it), so reading them copies nothing. The step is Chipmunk's cpSpaceStep, called directly too:
Space.step adds to it only Python bookkeeping the world never needs (bodies and shapes added or
removed during a step, post-step callbacks, a check of the bodies' masses, done here once).
"""

import numpy as np
import pymunk
import pymunk.batch as pb
from pymunk._chipmunk_cffi import ffi, lib

POSE = pb.BodyFields.POSITION | pb.BodyFields.ANGLE
"""A pose record: angle, x, y."""
VELOCITY = pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
"""A velocity record: vx, vy, angular velocity."""


class Bodies:
    """Bulk access to the bodies of `space`, whose first records must be those of `bodies`.

    velocities (R, 3): the records written into the space by step() (rows beyond the robots'
    left zero); poses (3 R + 3,): after step(), angle, x, y of record r at 3 r .. 3 r + 2.
    """

    def __init__(self, space: pymunk.Space, bodies: list[pymunk.Body]) -> None:
        ids = pb.Buffer()
        pb.get_space_bodies(space, pb.BodyFields.BODY_ID, ids)
        body_ids = np.frombuffer(ids.int_buf(), dtype=np.uintp)
        if [int(b) for b in body_ids[: len(bodies)]] != [b.id for b in bodies]:
            raise RuntimeError("pymunk batch record order differs from body order")
        records = len(body_ids)
        self.space = space
        self.velocities = np.zeros((records, 3))
        self.poses = np.zeros(3 * records + 3)
        self._velocity_buffer = pb.Buffer()
        self._velocity_buffer.set_float_buf(self.velocities)
        self._pose_buffer = pb.Buffer()
        self._pose_buffer.set_float_buf(self.poses)
        for b in bodies:  # what Space.step asserts before its first step
            if not (0.0 < b.mass < float("inf") and b.moment > 0.0):
                raise ValueError(f"a dynamic body needs 0 < mass < inf and moment > 0: {b}")
        self._set = self._batched(VELOCITY, self._velocity_buffer)
        self._get = self._batched(POSE, self._pose_buffer)
        self._calls = (lib.cpSpaceEachBody, lib.cpSpaceStep, space._space,
                       ffi.addressof(lib, "pmSpaceBodySetIteratorFuncBatched"), self._set,
                       self._velocity_buffer._float_arr,
                       ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched"), self._get,
                       self._pose_buffer._float_arr)

    @staticmethod
    def _batched(fields: pb.BodyFields, buffer: pb.Buffer):
        data = ffi.new("pmBatchedData *")
        data.fields = fields.value
        data.floatArray = buffer._float_arr
        data.intArray = buffer._int_arr
        return data

    def step(self, dt: float) -> None:
        """Set every body's velocities from `velocities`, step the space by dt, read the poses
        into `poses`: what pb.set_space_bodies, Space.step and pb.get_space_bodies do."""
        each, step, space, set_, set_data, velocities, get, get_data, poses = self._calls
        velocities.num = 0  # the setter reads the records from the first on
        each(space, set_, set_data)
        step(space, dt)
        poses.num = 0  # the getter appends from the first record on
        each(space, get, get_data)
