pub mod child;
pub mod gateway;
pub mod notify;
pub mod ports;
pub mod realtime;
pub mod run;
pub mod state;
pub mod state_writer;
