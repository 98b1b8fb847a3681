//! The online, incremental mapper (being written).
use crate::config::Config;
use crate::explore::Contacts;
use crate::map::KernelMap;

#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("the online mapper is not available yet")]
    NotReady,
}

#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct OnlineStats {}

pub struct OnlineMapper;
impl OnlineMapper {
    pub fn new(_c: &Config) -> Result<OnlineMapper, MapError> { Err(MapError::NotReady) }
    pub fn ingest_contacts(&mut self, _c: &Contacts, _batch: usize) -> Result<(), MapError> { Err(MapError::NotReady) }
    pub fn stats(&self) -> OnlineStats { OnlineStats {} }
    pub fn delta_rule(&self) -> String { String::new() }
    pub fn to_kernel_map(&self) -> KernelMap { KernelMap::default() }
}
