//! Run samples: compact snapshots of particles and contacts written during sampling
//! stages, read by the analysis. The analysis needs nothing else from the engine.
//!
//! # File layout (little endian), `samples/sample.<step>.bin`
//! ```text
//! magic  b"TALUSSMP"   version u32 = 1
//! step u64  time f64   lo [f64; 3]  hi [f64; 3]  periodic [u8; 3]
//! n_particles u64  n_contacts u64
//! particles, field by field: id u32, radius f32, mass f32, frozen u8, x [f32; 3], v [f32; 3]
//! contacts, field by field: id_a u32, id_b u32, force on a [f32; 3], branch x_a - x_b [f32; 3]
//! ```
//! Single precision keeps a 35,000-sphere snapshot near 2.5 MB; it resolves positions to
//! about 1e-6 of the box and forces to 1e-7 relative, far below the scatter of the averages.

use crate::error::{FormatError, Result};
use std::path::Path;

const MAGIC: &[u8; 8] = b"TALUSSMP";
const VERSION: u32 = 1;

/// One snapshot.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Sample {
    /// Step.
    pub step: u64,
    /// Time.
    pub time: f64,
    /// Box lower corner.
    pub lo: [f64; 3],
    /// Box upper corner.
    pub hi: [f64; 3],
    /// Periodic axes.
    pub periodic: [bool; 3],
    /// Particle ids.
    pub id: Vec<u32>,
    /// Radii.
    pub radius: Vec<f32>,
    /// Masses.
    pub mass: Vec<f32>,
    /// Frozen flags.
    pub frozen: Vec<bool>,
    /// Positions.
    pub x: Vec<[f32; 3]>,
    /// Velocities.
    pub v: Vec<[f32; 3]>,
    /// Contact: id of particle a.
    pub contact_a: Vec<u32>,
    /// Contact: id of particle b.
    pub contact_b: Vec<u32>,
    /// Contact force on a (b gets the opposite).
    pub contact_force: Vec<[f32; 3]>,
    /// Branch vector `x_a - x_b` (minimum image).
    pub contact_branch: Vec<[f32; 3]>,
}

impl Sample {
    /// The file's bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let n = self.id.len();
        let m = self.contact_a.len();
        let mut b = Vec::with_capacity(96 + n * 37 + m * 32);
        b.extend_from_slice(MAGIC);
        b.extend_from_slice(&VERSION.to_le_bytes());
        b.extend_from_slice(&self.step.to_le_bytes());
        b.extend_from_slice(&self.time.to_le_bytes());
        for v in self.lo.iter().chain(self.hi.iter()) {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend(self.periodic.iter().map(|&p| p as u8));
        b.extend_from_slice(&(n as u64).to_le_bytes());
        b.extend_from_slice(&(m as u64).to_le_bytes());
        self.id
            .iter()
            .for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
        self.radius
            .iter()
            .for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
        self.mass
            .iter()
            .for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
        b.extend(self.frozen.iter().map(|&f| f as u8));
        self.x
            .iter()
            .flatten()
            .for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
        self.v
            .iter()
            .flatten()
            .for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
        self.contact_a
            .iter()
            .for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
        self.contact_b
            .iter()
            .for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
        self.contact_force
            .iter()
            .flatten()
            .for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
        self.contact_branch
            .iter()
            .flatten()
            .for_each(|v| b.extend_from_slice(&v.to_le_bytes()));
        b
    }

    /// Parses a file's bytes (`path` for messages).
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self> {
        let mut r = Reader {
            b: bytes,
            at: 0,
            path,
        };
        if r.take(8)? != MAGIC {
            return Err(FormatError::parse(
                path,
                0,
                "not a Talus sample file (bad magic)",
            ));
        }
        let version = r.u32()?;
        if version != VERSION {
            return Err(FormatError::parse(
                path,
                0,
                format!("sample format version {version}, expected {VERSION}"),
            ));
        }
        let mut s = Sample {
            step: r.u64()?,
            time: r.f64()?,
            ..Default::default()
        };
        for a in 0..3 {
            s.lo[a] = r.f64()?;
        }
        for a in 0..3 {
            s.hi[a] = r.f64()?;
        }
        for a in 0..3 {
            s.periodic[a] = r.take(1)?[0] != 0;
        }
        let n = r.u64()? as usize;
        let m = r.u64()? as usize;
        let need = n * 37 + m * 32;
        if bytes.len() - r.at != need {
            return Err(FormatError::parse(
                path,
                0,
                format!("sample file size does not match {n} particles and {m} contacts"),
            ));
        }
        s.id = (0..n).map(|_| r.u32()).collect::<Result<_>>()?;
        s.radius = (0..n).map(|_| r.f32()).collect::<Result<_>>()?;
        s.mass = (0..n).map(|_| r.f32()).collect::<Result<_>>()?;
        s.frozen = (0..n)
            .map(|_| r.take(1).map(|b| b[0] != 0))
            .collect::<Result<_>>()?;
        s.x = (0..n).map(|_| r.f32x3()).collect::<Result<_>>()?;
        s.v = (0..n).map(|_| r.f32x3()).collect::<Result<_>>()?;
        s.contact_a = (0..m).map(|_| r.u32()).collect::<Result<_>>()?;
        s.contact_b = (0..m).map(|_| r.u32()).collect::<Result<_>>()?;
        s.contact_force = (0..m).map(|_| r.f32x3()).collect::<Result<_>>()?;
        s.contact_branch = (0..m).map(|_| r.f32x3()).collect::<Result<_>>()?;
        Ok(s)
    }

    /// Reads a sample file.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| FormatError::io(path, e))?;
        Self::from_bytes(path, &bytes)
    }
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
    path: &'a Path,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8]> {
        if self.at + n > self.b.len() {
            return Err(FormatError::parse(self.path, 0, "sample file ends early"));
        }
        let s = &self.b[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn f32(&mut self) -> Result<f32> {
        Ok(f32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn f32x3(&mut self) -> Result<[f32; 3]> {
        Ok([self.f32()?, self.f32()?, self.f32()?])
    }
}

/// Sample files of a run directory, in step order.
pub fn list_samples(run_dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    let dir = run_dir.join("samples");
    let mut out: Vec<(u64, std::path::PathBuf)> = Vec::new();
    let rd = match std::fs::read_dir(&dir) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(FormatError::io(&dir, e)),
    };
    for e in rd {
        let e = e.map_err(|err| FormatError::io(&dir, err))?;
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(step) = name
            .strip_prefix("sample.")
            .and_then(|s| s.strip_suffix(".bin"))
            .and_then(|s| s.parse::<u64>().ok())
        {
            out.push((step, e.path()));
        }
    }
    out.sort();
    Ok(out.into_iter().map(|(_, p)| p).collect())
}

/// File name of the sample at `step`.
pub fn sample_file_name(step: u64) -> String {
    format!("sample.{step:012}.bin")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        let s = Sample {
            step: 42,
            time: 0.5,
            lo: [0.0; 3],
            hi: [1.0, 2.0, 3.0],
            periodic: [false, true, false],
            id: vec![1, 2],
            radius: vec![0.05, 0.05],
            mass: vec![1e-3, 1e-3],
            frozen: vec![true, false],
            x: vec![[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]],
            v: vec![[0.0; 3], [1.0, 2.0, 3.0]],
            contact_a: vec![1],
            contact_b: vec![2],
            contact_force: vec![[1.0, 0.0, -1.0]],
            contact_branch: vec![[-0.1, 0.0, 0.0]],
        };
        let b = s.to_bytes();
        let back = Sample::from_bytes(Path::new("x.bin"), &b).unwrap();
        assert_eq!(back, s);
        let e = Sample::from_bytes(Path::new("x.bin"), &b[..b.len() - 1])
            .unwrap_err()
            .to_string();
        assert!(e.contains("does not match"), "{e}");
    }
}
