"""Protobuf descriptors of wbc's own message types in a recording.

The two message types, ``wbc.ControllerStep`` and ``wbc.PlantState``, are built here from
``descriptor_pb2`` at import time (no ``.proto`` file, no protoc). The serialized
``FileDescriptorSet`` (:data:`FILE_DESCRIPTOR_SET`) is embedded in every recording as the MCAP
schema data, so that any protobuf-aware tool (Foxglove, the mcap CLI, ``mcap-protobuf-support``)
decodes the messages without this package. The equivalent ``.proto`` text is
:data:`PROTO_SOURCE` (documentation only; it is not parsed).

Field numbers are part of the file format: never renumber or reuse one; add new fields with new
numbers (readers ignore unknown fields).
"""

from __future__ import annotations

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

__all__ = [
    "CONTROLLER_STEP",
    "CONTROLLER_STEP_FIELDS",
    "FILE_DESCRIPTOR_SET",
    "FILE_NAME",
    "PACKAGE",
    "PLANT_STATE",
    "PLANT_STATE_FIELDS",
    "PROTO_SOURCE",
    "ControllerStep",
    "PlantState",
    "message_classes_from_schema",
]

PACKAGE = "wbc"
FILE_NAME = "wbc/records.proto"
CONTROLLER_STEP = "wbc.ControllerStep"
PLANT_STATE = "wbc.PlantState"

_F = descriptor_pb2.FieldDescriptorProto
_OPT = _F.LABEL_OPTIONAL
_REP = _F.LABEL_REPEATED

# (name, number, type, label)
CONTROLLER_STEP_FIELDS: tuple[tuple[str, int, int, int], ...] = (
    ("controller", 1, _F.TYPE_STRING, _OPT),
    ("driving", 2, _F.TYPE_BOOL, _OPT),
    ("force_desired", 3, _F.TYPE_DOUBLE, _REP),
    ("force", 4, _F.TYPE_DOUBLE, _REP),
    ("tau", 5, _F.TYPE_DOUBLE, _REP),
    ("tau_lower", 6, _F.TYPE_DOUBLE, _REP),
    ("tau_upper", 7, _F.TYPE_DOUBLE, _REP),
    ("limits_hit", 8, _F.TYPE_INT32, _REP),
    ("status", 9, _F.TYPE_STRING, _OPT),
    ("iterations", 10, _F.TYPE_INT32, _OPT),
    ("solve_time_s", 11, _F.TYPE_DOUBLE, _OPT),
    ("fallback", 12, _F.TYPE_BOOL, _OPT),
    ("damped", 13, _F.TYPE_BOOL, _OPT),
    ("force_ratio", 14, _F.TYPE_DOUBLE, _OPT),
    ("force_angle_rad", 15, _F.TYPE_DOUBLE, _OPT),
    ("contact_forces", 16, _F.TYPE_DOUBLE, _REP),
    ("cone_violation", 17, _F.TYPE_DOUBLE, _OPT),
    ("task_desired", 18, _F.TYPE_DOUBLE, _REP),
    ("task_achieved", 19, _F.TYPE_DOUBLE, _REP),
    ("task_tracking_error", 20, _F.TYPE_DOUBLE, _REP),
)

PLANT_STATE_FIELDS: tuple[tuple[str, int, int, int], ...] = (
    ("time_s", 1, _F.TYPE_DOUBLE, _OPT),
    ("ee_position", 2, _F.TYPE_DOUBLE, _REP),
    ("target_position", 3, _F.TYPE_DOUBLE, _REP),
    ("tracking_error", 4, _F.TYPE_DOUBLE, _OPT),
    ("momentum", 5, _F.TYPE_DOUBLE, _REP),
    ("kinetic_energy", 6, _F.TYPE_DOUBLE, _OPT),
    ("q", 7, _F.TYPE_DOUBLE, _REP),
    ("v", 8, _F.TYPE_DOUBLE, _REP),
    ("contact_forces", 9, _F.TYPE_DOUBLE, _REP),
    ("contact_slip", 10, _F.TYPE_DOUBLE, _REP),
    ("contact_lift", 11, _F.TYPE_DOUBLE, _REP),
    ("joint_limit_violations", 12, _F.TYPE_INT32, _OPT),
    ("joint_limit_excess", 13, _F.TYPE_DOUBLE, _OPT),
    ("velocity_limit_violations", 14, _F.TYPE_INT32, _OPT),
    ("velocity_limit_excess", 15, _F.TYPE_DOUBLE, _OPT),
)

PROTO_SOURCE = """\
syntax = "proto3";
package wbc;

// One controller's answer at one control step (topic /<run>/controllers/<controller>).
message ControllerStep {
  string controller = 1;              // controller name
  bool driving = 2;                   // this controller's torques drive the plant in this run
  repeated double force_desired = 3;  // desired task force F_d
  repeated double force = 4;          // task force produced by tau
  repeated double tau = 5;            // actuated-joint torques [N m or N]
  repeated double tau_lower = 6;      // torque lower limits
  repeated double tau_upper = 7;      // torque upper limits
  repeated int32 limits_hit = 8;      // indices into tau of the limits that are active
  string status = 9;                  // solver / mapping status ("ok", ...)
  int32 iterations = 10;              // solver iterations (0 for closed-form mappings)
  double solve_time_s = 11;           // wall-clock time of the solve [s]
  bool fallback = 12;                 // a fallback mapping was used
  bool damped = 13;                   // damped least squares was used
  double force_ratio = 14;            // |force| / |force_desired| (0 when |force_desired| ~ 0)
  double force_angle_rad = 15;        // angle between force and force_desired [rad]
  repeated double contact_forces = 16;// contact forces lambda these torques would produce,
                                      // stacked [force; moment] per contact, contact frame
                                      // [N, N m]; absent in runs without contacts
  double cone_violation = 17;         // how far lambda is outside the friction cones [N]
                                      // (0 inside); absent in runs without contacts
  repeated double task_desired = 18;  // per task of the controller (metadata record
                                      // run/<run>/tasks/<controller>), stacked in its order:
                                      // what the task asks (force tasks: force [N, N m];
                                      // motion tasks: desired acceleration [m/s2, rad/s2]);
                                      // absent for controllers without declared tasks
  repeated double task_achieved = 19; // what the torques give each task, same rows and units
  repeated double task_tracking_error = 20; // one per task: distance of the task from its
                                      // target [m or rad]; NaN for a task without target
}

// State of the simulated robot at one step (topic /<run>/plant).
message PlantState {
  double time_s = 1;                  // simulation time [s]
  repeated double ee_position = 2;    // end-effector position in world [m] (3)
  repeated double target_position = 3;// target position in world [m] (3)
  double tracking_error = 4;          // |ee_position - target_position| [m]
  repeated double momentum = 5;       // whole-robot momentum, linear then angular (6)
  double kinetic_energy = 6;          // [J]
  repeated double q = 7;              // configuration (pinocchio order)
  repeated double v = 8;              // generalized velocity (pinocchio order)
  repeated double contact_forces = 9; // the simulator's contact forces lambda, stacked
                                      // [force; moment] per contact, contact frame [N, N m];
                                      // absent in runs without contacts
  repeated double contact_slip = 10;  // per contact frame: horizontal distance of its origin
                                      // from where it started [m]; only from plants whose
                                      // contacts can slip (MuJoCo), else absent
  repeated double contact_lift = 11;  // per contact frame: height of its origin above the
                                      // floor z = 0 [m] (< 0: a soft contact's penetration);
                                      // as contact_slip
  int32 joint_limit_violations = 12;  // joints outside their URDF position limits by more
                                      // than the tolerance (metadata run/<run>/joint_limits)
  double joint_limit_excess = 13;     // largest distance beyond a position limit [rad or m]
                                      // (0 inside)
  int32 velocity_limit_violations = 14; // joints whose |v| exceeds the velocity limit
  double velocity_limit_excess = 15;  // largest |v| - v_max [rad/s or m/s] (0 inside);
                                      // 12-15 absent in runs whose plant declared no limits
}
"""


def _file_descriptor_proto() -> descriptor_pb2.FileDescriptorProto:
    fdp = descriptor_pb2.FileDescriptorProto()
    fdp.name = FILE_NAME
    fdp.package = PACKAGE
    fdp.syntax = "proto3"
    for msg_name, fields in (("ControllerStep", CONTROLLER_STEP_FIELDS), ("PlantState", PLANT_STATE_FIELDS)):
        mdp = fdp.message_type.add()
        mdp.name = msg_name
        for name, number, ftype, label in fields:
            f = mdp.field.add()
            f.name = name
            f.json_name = "".join(p if i == 0 else p.capitalize() for i, p in enumerate(name.split("_")))
            f.number = number
            f.type = ftype
            f.label = label
    return fdp


_FDP = _file_descriptor_proto()
_FDS = descriptor_pb2.FileDescriptorSet()
_FDS.file.add().CopyFrom(_FDP)

#: The schema data written to the MCAP Schema records of both message types.
FILE_DESCRIPTOR_SET: bytes = _FDS.SerializeToString(deterministic=True)

# A private pool: no clash with anything a user registers in the default pool.
_POOL = descriptor_pool.DescriptorPool()
_POOL.Add(_FDP)

ControllerStep = message_factory.GetMessageClass(_POOL.FindMessageTypeByName(CONTROLLER_STEP))
PlantState = message_factory.GetMessageClass(_POOL.FindMessageTypeByName(PLANT_STATE))


def message_classes_from_schema(schema_data: bytes) -> dict[str, type]:
    """Build message classes from a serialized FileDescriptorSet (as stored in an MCAP schema).

    Returns a dict full name -> class for every top-level message of every file in the set. Works
    for any self-contained set (dependencies included), not only wbc's.
    """
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    by_name = {f.name: f for f in fds.file}
    added: set[str] = set()

    def add(fdp: descriptor_pb2.FileDescriptorProto) -> None:
        if fdp.name in added:
            return
        for dep in fdp.dependency:
            if dep in by_name:
                add(by_name[dep])
        pool.Add(fdp)
        added.add(fdp.name)

    for fdp in fds.file:
        add(fdp)
    out: dict[str, type] = {}
    for fdp in fds.file:
        prefix = f"{fdp.package}." if fdp.package else ""
        for m in fdp.message_type:
            out[prefix + m.name] = message_factory.GetMessageClass(
                pool.FindMessageTypeByName(prefix + m.name)
            )
    return out
