//! The data sets' text formats, file by file: MOTChallenge (`gt.txt`, results, `seqinfo.ini`)
//! and JRDB (stitched-panorama label JSON, tracking text), with the field parsing they share.
//!
//! These read and write single files; [`crate::dataset`] walks the folder layouts built from them.

mod fields;
pub mod jrdb;
pub mod mot;
