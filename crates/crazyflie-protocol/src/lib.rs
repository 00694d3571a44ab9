//! Layer: Crazyflie protocol bytes <-> types. Pure, sans-IO.
