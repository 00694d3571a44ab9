//! The link's view of the wire types: re-exports of the protocol crate's codec types under
//! the names the client uses. Nothing here builds or parses bytes itself; that is
//! `lhgeo-crazyflie-protocol`'s job.

pub use lhgeo_crazyflie_protocol::crtp::{Channel, CrtpPacket, Port};
pub use lhgeo_crazyflie_protocol::lighthouse::{BsCalibration as CalibrationRecord, BsGeometry as GeometryRecord};
pub use lhgeo_crazyflie_protocol::localization::{f16_to_f32, f32_to_f16_firmware};

pub use lhgeo_crazyflie_protocol::usb::DataRate;

// ---------------------------------------------------------------- params ---

pub use lhgeo_crazyflie_protocol::param::{ParamType as ValueType, ParamValue as Value};
