//! VTK XML unstructured grids of particles (`.vtu`, one vertex per particle) and the PVD
//! time series that lists them, for ParaView.

use crate::error::Result;
use crate::io::write_atomic;
use std::fmt::Write as _;
use std::path::Path;

/// Particle data of one frame.
pub struct VtuFrame<'a> {
    /// Positions.
    pub x: &'a [[f64; 3]],
    /// Ids.
    pub id: &'a [u64],
    /// Types (1-based).
    pub kind: &'a [u32],
    /// Radii.
    pub radius: &'a [f64],
    /// Velocities.
    pub v: &'a [[f64; 3]],
    /// Angular velocities.
    pub omega: &'a [[f64; 3]],
    /// Forces.
    pub f: &'a [[f64; 3]],
}

fn base64(bytes: &[u8]) -> String {
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let b = [c[0], *c.get(1).unwrap_or(&0), *c.get(2).unwrap_or(&0)];
        let n = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        out.push(T[(n >> 18) as usize & 63] as char);
        out.push(T[(n >> 12) as usize & 63] as char);
        out.push(if c.len() > 1 {
            T[(n >> 6) as usize & 63] as char
        } else {
            '='
        });
        out.push(if c.len() > 2 {
            T[n as usize & 63] as char
        } else {
            '='
        });
    }
    out
}

/// A binary data array (VTK "binary" format: base64 of a 32-bit byte count and the data).
fn data_array(out: &mut String, name: &str, ty: &str, components: usize, data: &[u8]) {
    let mut block = (data.len() as u32).to_le_bytes().to_vec();
    block.extend_from_slice(data);
    let _ = writeln!(
        out,
        "        <DataArray type=\"{ty}\" Name=\"{name}\" NumberOfComponents=\"{components}\" format=\"binary\">{}</DataArray>",
        base64(&block)
    );
}

fn f64s<'a>(it: impl Iterator<Item = &'a f64>) -> Vec<u8> {
    it.flat_map(|v| v.to_le_bytes()).collect()
}

/// The text of a `.vtu` file.
pub fn vtu_text(frame: &VtuFrame) -> String {
    let n = frame.x.len();
    let mut s = String::new();
    s.push_str("<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"0.1\" byte_order=\"LittleEndian\" header_type=\"UInt32\">\n");
    let _ = writeln!(
        s,
        "  <UnstructuredGrid>\n    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">"
    );
    s.push_str("      <PointData Scalars=\"radius\" Vectors=\"velocity\">\n");
    data_array(
        &mut s,
        "id",
        "Int64",
        1,
        &frame
            .id
            .iter()
            .flat_map(|v| (*v as i64).to_le_bytes())
            .collect::<Vec<_>>(),
    );
    data_array(
        &mut s,
        "type",
        "Int32",
        1,
        &frame
            .kind
            .iter()
            .flat_map(|v| (*v as i32).to_le_bytes())
            .collect::<Vec<_>>(),
    );
    data_array(&mut s, "radius", "Float64", 1, &f64s(frame.radius.iter()));
    data_array(
        &mut s,
        "velocity",
        "Float64",
        3,
        &f64s(frame.v.iter().flatten()),
    );
    data_array(
        &mut s,
        "omega",
        "Float64",
        3,
        &f64s(frame.omega.iter().flatten()),
    );
    data_array(
        &mut s,
        "force",
        "Float64",
        3,
        &f64s(frame.f.iter().flatten()),
    );
    s.push_str("      </PointData>\n      <Points>\n");
    data_array(
        &mut s,
        "Points",
        "Float64",
        3,
        &f64s(frame.x.iter().flatten()),
    );
    s.push_str("      </Points>\n      <Cells>\n");
    data_array(
        &mut s,
        "connectivity",
        "Int64",
        1,
        &(0..n as i64)
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<_>>(),
    );
    data_array(
        &mut s,
        "offsets",
        "Int64",
        1,
        &(1..=n as i64)
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<_>>(),
    );
    data_array(&mut s, "types", "UInt8", 1, &vec![1u8; n]);
    s.push_str("      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n");
    s
}

/// Writes the PVD collection listing `(time, file name relative to the PVD)` atomically.
pub fn write_pvd(path: &Path, frames: &[(f64, String)]) -> Result<()> {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\">\n  <Collection>\n",
    );
    for (t, f) in frames {
        let _ = writeln!(
            s,
            "    <DataSet timestep=\"{t:?}\" group=\"\" part=\"0\" file=\"{f}\"/>"
        );
    }
    s.push_str("  </Collection>\n</VTKFile>\n");
    write_atomic(path, s.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_the_rfc_examples() {
        assert_eq!(base64(b"f"), "Zg==");
        assert_eq!(base64(b"fo"), "Zm8=");
        assert_eq!(base64(b"foobar"), "Zm9vYmFy");
    }

    #[test]
    fn vtu_has_one_vertex_per_particle() {
        let x = [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]];
        let z = [[0.0; 3]; 2];
        let f = VtuFrame {
            x: &x,
            id: &[1, 2],
            kind: &[1, 1],
            radius: &[0.5, 0.5],
            v: &z,
            omega: &z,
            f: &z,
        };
        let t = vtu_text(&f);
        assert!(t.contains("NumberOfPoints=\"2\" NumberOfCells=\"2\""));
        assert_eq!(t.matches("<DataArray").count(), 10);
    }
}
