//! LAMMPS interop: `read_data` files (`atom_style sphere`) and `dump custom` text.

use crate::error::{FormatError, Result};
use crate::io::read_text;
use std::fmt::Write as _;
use std::path::Path;

/// One atom of a data file (`atom_style sphere`).
#[derive(Clone, Debug, PartialEq)]
pub struct DataAtom {
    /// Atom id.
    pub id: u64,
    /// Atom type, 1-based as in the file.
    pub kind: u32,
    /// Diameter (length).
    pub diameter: f64,
    /// Density (mass/length^3).
    pub density: f64,
    /// Position.
    pub x: [f64; 3],
    /// Image flags (zero when absent).
    pub image: [i32; 3],
    /// Velocity (zero when the file has no Velocities section).
    pub v: [f64; 3],
    /// Angular velocity.
    pub omega: [f64; 3],
}

/// A LAMMPS data file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LammpsData {
    /// First line.
    pub title: String,
    /// Number of atom types.
    pub n_types: usize,
    /// Box lower corner.
    pub lo: [f64; 3],
    /// Box upper corner.
    pub hi: [f64; 3],
    /// Atoms, in file order.
    pub atoms: Vec<DataAtom>,
}

/// Words of a data-file line kept by [`LammpsData::parse`] (more than any line it reads
/// has; the rest are counted only).
const WORDS: usize = 12;

/// A line's first [`WORDS`] words and the number of all its words.
struct Words<'a> {
    kept: &'a [&'a str],
    count: usize,
}

impl<'a> Words<'a> {
    /// The number of words on the line.
    fn len(&self) -> usize {
        self.count
    }
}

impl<'a> std::ops::Index<usize> for Words<'a> {
    type Output = &'a str;
    fn index(&self, k: usize) -> &&'a str {
        &self.kept[k]
    }
}

/// A hasher for atom ids (a multiplication: ids are not chosen by an adversary, and the
/// map of a large data file is filled and read once per atom).
#[derive(Clone, Copy, Default)]
struct IdHash;

impl std::hash::BuildHasher for IdHash {
    type Hasher = IdHasher;
    fn build_hasher(&self) -> IdHasher {
        IdHasher(0)
    }
}

/// [`IdHash`]'s hasher.
struct IdHasher(u64);

impl std::hash::Hasher for IdHasher {
    fn finish(&self) -> u64 {
        // (the product's low bits depend on the id's low bits only, and the map indexes by
        // the low bits: the well-mixed middle bits are rotated down, so that ids spaced
        // by a power of two do not share buckets)
        self.0.rotate_left(26)
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(8) ^ b as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
        }
    }
    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0 ^ x).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
}

fn num<T: std::str::FromStr>(path: &Path, line: usize, what: &str, s: Option<&str>) -> Result<T> {
    let s = s.ok_or_else(|| FormatError::parse(path, line, format!("missing {what}")))?;
    s.parse::<T>().map_err(|_| {
        FormatError::parse(path, line, format!("{what}: cannot read '{s}' as a number"))
    })
}

impl LammpsData {
    /// Reads a data file (plain or gzip). Only what `atom_style sphere` needs is kept;
    /// sections other than Atoms and Velocities are skipped.
    pub fn read(path: &Path) -> Result<Self> {
        Self::read_with(path, false)
    }

    /// [`LammpsData::read`]; with `overlap`, a gzip file is decompressed on a second
    /// thread while its first lines are parsed (see [`LammpsData::from_bytes`]).
    pub fn read_with(path: &Path, overlap: bool) -> Result<Self> {
        let raw = crate::io::read_bytes(path)?;
        Self::from_bytes(path, &raw, overlap)
    }

    /// Parses data-file text (`path` is used in messages only).
    pub fn parse(path: &Path, text: &str) -> Result<Self> {
        let mut parser = DataParser::new(path, text.len());
        parser.lines(text)?;
        parser.finish()
    }

    /// Reads data-file bytes, plain or gzip (`path` is used in messages only); with
    /// `overlap`, a gzip file is decompressed on a second thread while its first pieces
    /// are parsed (the same result, and the same first error, as [`LammpsData::parse`]
    /// of the whole text).
    pub fn from_bytes(path: &Path, raw: &[u8], overlap: bool) -> Result<Self> {
        let mut parser = DataParser::new(path, crate::io::text_len_hint(raw));
        crate::io::text_pieces(path, raw, overlap, &mut |piece| parser.lines(piece))?;
        parser.finish()
    }

    /// The file's text (`%.17g`-equivalent, so values round-trip exactly).
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "{}\n", self.title);
        let _ = writeln!(s, "{} atoms", self.atoms.len());
        let _ = writeln!(s, "{} atom types\n", self.n_types);
        for (a, n) in ["x", "y", "z"].iter().enumerate() {
            let _ = writeln!(s, "{:?} {:?} {n}lo {n}hi", self.lo[a], self.hi[a]);
        }
        let _ = writeln!(s, "\nAtoms # sphere\n");
        for a in &self.atoms {
            let _ = writeln!(
                s,
                "{} {} {:?} {:?} {:?} {:?} {:?} {} {} {}",
                a.id,
                a.kind,
                a.diameter,
                a.density,
                a.x[0],
                a.x[1],
                a.x[2],
                a.image[0],
                a.image[1],
                a.image[2]
            );
        }
        let _ = writeln!(s, "\nVelocities\n");
        for a in &self.atoms {
            let _ = writeln!(
                s,
                "{} {:?} {:?} {:?} {:?} {:?} {:?}",
                a.id, a.v[0], a.v[1], a.v[2], a.omega[0], a.omega[1], a.omega[2]
            );
        }
        s
    }
}

/// [`LammpsData::parse`] line by line: the text may come in pieces of whole lines.
struct DataParser<'p> {
    path: &'p Path,
    d: LammpsData,
    /// Lines read so far (the next line's number is this plus one).
    read: usize,
    /// Room to reserve for the atoms (text length / 16, a bound for any file).
    room: usize,
    n_atoms: Option<usize>,
    section: Option<String>,
    by_id: std::collections::HashMap<u64, usize, IdHash>,
    velocities_seen: usize,
    boxes: [bool; 3],
}

impl<'p> DataParser<'p> {
    /// A parser for a text of about `len` bytes.
    fn new(path: &'p Path, len: usize) -> Self {
        DataParser {
            path,
            d: LammpsData::default(),
            read: 0,
            room: len / 16,
            n_atoms: None,
            section: None,
            by_id: Default::default(),
            velocities_seen: 0,
            boxes: [false; 3],
        }
    }

    /// Parses the lines of `text` (whole lines, as `str::lines` splits them).
    fn lines(&mut self, text: &str) -> Result<()> {
        let path = self.path;
        let DataParser {
            d,
            read,
            room,
            n_atoms,
            section,
            by_id,
            velocities_seen,
            boxes,
            ..
        } = self;
        for raw in text.lines() {
            *read += 1;
            let ln = *read;
            if ln == 1 {
                d.title = raw.trim().to_string();
                continue;
            }
            let line = match raw.find('#') {
                Some(h) => &raw[..h],
                None => raw,
            };
            // the line's words (the first WORDS kept, all counted), without an allocation
            let mut kept = [""; WORDS];
            let mut count = 0usize;
            for w in line.split_ascii_whitespace() {
                if count < WORDS {
                    kept[count] = w;
                }
                count += 1;
            }
            if count == 0 {
                continue;
            }
            let line = line.trim_ascii();
            let words = Words {
                kept: &kept[..count.min(WORDS)],
                count,
            };
            // (an id parses as an integer first, the cheaper test; an integer is a number)
            let first_is_number =
                words[0].parse::<u64>().is_ok() || words[0].parse::<f64>().is_ok();
            if !first_is_number {
                // a section header
                let name = words[0];
                match name {
                    "Atoms" | "Velocities" => {}
                    _ => {}
                }
                if name == "Atoms" {
                    if let Some(style) = raw.split('#').nth(1).map(str::trim) {
                        if !style.is_empty() && style != "sphere" {
                            return Err(FormatError::parse(
                                path,
                                ln,
                                format!("Atoms section is atom_style '{style}'; only 'sphere' is supported"),
                            ));
                        }
                    }
                }
                *section = Some(name.to_string());
                continue;
            }
            match section.as_deref() {
                None => {
                    // header keywords
                    if line.ends_with("atoms") && words.len() == 2 {
                        let n: usize = num(path, ln, "number of atoms", Some(words[0]))?;
                        // (room for what the header announces, within reason for a bad one)
                        let room = n.min(*room);
                        by_id.reserve(room);
                        d.atoms.reserve(room);
                        *n_atoms = Some(n);
                    } else if line.ends_with("atom types") {
                        d.n_types = num(path, ln, "number of atom types", Some(words[0]))?;
                    } else if words.len() == 4 && (words[2], words[3]) == ("xlo", "xhi") {
                        d.lo[0] = num(path, ln, "xlo", Some(words[0]))?;
                        d.hi[0] = num(path, ln, "xhi", Some(words[1]))?;
                        boxes[0] = true;
                    } else if words.len() == 4 && (words[2], words[3]) == ("ylo", "yhi") {
                        d.lo[1] = num(path, ln, "ylo", Some(words[0]))?;
                        d.hi[1] = num(path, ln, "yhi", Some(words[1]))?;
                        boxes[1] = true;
                    } else if words.len() == 4 && (words[2], words[3]) == ("zlo", "zhi") {
                        d.lo[2] = num(path, ln, "zlo", Some(words[0]))?;
                        d.hi[2] = num(path, ln, "zhi", Some(words[1]))?;
                        boxes[2] = true;
                    } else if line.ends_with("xy xz yz") {
                        return Err(FormatError::parse(
                            path,
                            ln,
                            "triclinic boxes (xy xz yz) are not supported",
                        ));
                    }
                    // other header lines (bonds, extra/...) are ignored
                }
                Some("Atoms") => {
                    if words.len() != 7 && words.len() != 10 {
                        return Err(FormatError::parse(
                            path,
                            ln,
                            format!(
                                "Atoms (sphere): expected 'id type diameter density x y z [ix iy iz]', got {} fields",
                                words.len()
                            ),
                        ));
                    }
                    let mut a = DataAtom {
                        id: num(path, ln, "atom id", Some(words[0]))?,
                        kind: num(path, ln, "atom type", Some(words[1]))?,
                        diameter: num(path, ln, "diameter", Some(words[2]))?,
                        density: num(path, ln, "density", Some(words[3]))?,
                        x: [
                            num(path, ln, "x", Some(words[4]))?,
                            num(path, ln, "y", Some(words[5]))?,
                            num(path, ln, "z", Some(words[6]))?,
                        ],
                        image: [0; 3],
                        v: [0.0; 3],
                        omega: [0.0; 3],
                    };
                    if words.len() == 10 {
                        for c in 0..3 {
                            a.image[c] = num(path, ln, "image flag", Some(words[7 + c]))?;
                        }
                    }
                    if a.kind == 0 || (d.n_types > 0 && a.kind as usize > d.n_types) {
                        return Err(FormatError::parse(
                            path,
                            ln,
                            format!("atom type {} outside 1..{}", a.kind, d.n_types),
                        ));
                    }
                    if a.diameter <= 0.0 || !a.diameter.is_finite() {
                        return Err(FormatError::parse(
                            path,
                            ln,
                            format!("diameter must be > 0 (got {})", a.diameter),
                        ));
                    }
                    if a.density <= 0.0 || !a.density.is_finite() {
                        return Err(FormatError::parse(
                            path,
                            ln,
                            format!("density must be > 0 (got {})", a.density),
                        ));
                    }
                    if by_id.insert(a.id, d.atoms.len()).is_some() {
                        return Err(FormatError::parse(
                            path,
                            ln,
                            format!("atom id {} appears twice", a.id),
                        ));
                    }
                    d.atoms.push(a);
                }
                Some("Velocities") => {
                    if words.len() != 7 {
                        return Err(FormatError::parse(
                            path,
                            ln,
                            format!("Velocities (sphere): expected 'id vx vy vz wx wy wz', got {} fields", words.len()),
                        ));
                    }
                    let id: u64 = num(path, ln, "atom id", Some(words[0]))?;
                    // (data files list their velocities in the order of their atoms: the
                    // next atom is looked at before the map, whose lookups miss the caches)
                    let next = d.atoms.get(*velocities_seen).filter(|a| a.id == id);
                    let k = if next.is_some() {
                        *velocities_seen
                    } else {
                        *by_id.get(&id).ok_or_else(|| {
                            FormatError::parse(
                                path,
                                ln,
                                format!("Velocities: atom id {id} is not in the Atoms section"),
                            )
                        })?
                    };
                    for c in 0..3 {
                        d.atoms[k].v[c] = num(path, ln, "velocity", Some(words[1 + c]))?;
                        d.atoms[k].omega[c] =
                            num(path, ln, "angular velocity", Some(words[4 + c]))?;
                    }
                    *velocities_seen += 1;
                }
                Some(_) => {}
            }
        }
        Ok(())
    }

    /// The data read, once every line is in.
    fn finish(self) -> Result<LammpsData> {
        let DataParser {
            path,
            d,
            n_atoms,
            velocities_seen,
            boxes,
            ..
        } = self;
        if let Some(n) = n_atoms {
            if n != d.atoms.len() {
                return Err(FormatError::parse(
                    path,
                    0,
                    format!(
                        "header says {n} atoms, the Atoms section has {}",
                        d.atoms.len()
                    ),
                ));
            }
        }
        if velocities_seen > 0 && velocities_seen != d.atoms.len() {
            return Err(FormatError::parse(
                path,
                0,
                format!(
                    "Velocities has {velocities_seen} lines for {} atoms",
                    d.atoms.len()
                ),
            ));
        }
        for (a, name) in ["x", "y", "z"].iter().enumerate() {
            if !boxes[a] {
                return Err(FormatError::parse(
                    path,
                    0,
                    format!("missing '{name}lo {name}hi' line"),
                ));
            }
        }
        Ok(d)
    }
}

/// One atom row of a dump frame.
#[derive(Clone, Debug, PartialEq)]
pub struct DumpAtom {
    /// Atom id.
    pub id: u64,
    /// Atom type (1-based).
    pub kind: u32,
    /// Radius.
    pub radius: f64,
    /// Position, velocity, angular velocity, force, torque.
    pub x: [f64; 3],
    /// Velocity.
    pub v: [f64; 3],
    /// Angular velocity.
    pub omega: [f64; 3],
    /// Force.
    pub f: [f64; 3],
    /// Torque.
    pub tq: [f64; 3],
}

/// Column names of the frames Talus writes (OVITO reads them).
pub const DUMP_COLUMNS: &str =
    "id type radius x y z vx vy vz omegax omegay omegaz fx fy fz tqx tqy tqz";

/// Appends one `dump custom` frame to `out`. `boundary` is LAMMPS' two-letter code per axis
/// (`pp` periodic, `ff` fixed). Floats are written in shortest round-trip form.
pub fn write_dump_frame(
    out: &mut String,
    step: u64,
    lo: [f64; 3],
    hi: [f64; 3],
    boundary: [&str; 3],
    atoms: &[DumpAtom],
) {
    let _ = writeln!(
        out,
        "ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{}",
        atoms.len()
    );
    let _ = writeln!(
        out,
        "ITEM: BOX BOUNDS {} {} {}",
        boundary[0], boundary[1], boundary[2]
    );
    for a in 0..3 {
        let _ = writeln!(out, "{:?} {:?}", lo[a], hi[a]);
    }
    let _ = writeln!(out, "ITEM: ATOMS {DUMP_COLUMNS}");
    for a in atoms {
        let _ = write!(out, "{} {} {:?}", a.id, a.kind, a.radius);
        for v in [a.x, a.v, a.omega, a.f, a.tq] {
            for c in v {
                let _ = write!(out, " {c:?}");
            }
        }
        out.push('\n');
    }
}

/// A frame read from a dump: the step and rows keyed by column name.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DumpFrame {
    /// Time step.
    pub step: u64,
    /// Column names.
    pub columns: Vec<String>,
    /// One row per atom.
    pub rows: Vec<Vec<f64>>,
}

impl DumpFrame {
    /// Index of column `name`.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }
}

/// Reads every frame of a `dump custom` text file.
pub fn read_dump(path: &Path) -> Result<Vec<DumpFrame>> {
    let text = read_text(path)?;
    let lines: Vec<&str> = text.lines().collect();
    let mut frames = Vec::new();
    let mut k = 0;
    while k < lines.len() {
        if !lines[k].starts_with("ITEM: TIMESTEP") {
            k += 1;
            continue;
        }
        let step: u64 = num(path, k + 2, "timestep", lines.get(k + 1).map(|s| s.trim()))?;
        let n: usize = num(
            path,
            k + 4,
            "number of atoms",
            lines.get(k + 3).map(|s| s.trim()),
        )?;
        let header = lines
            .get(k + 8)
            .filter(|l| l.starts_with("ITEM: ATOMS"))
            .ok_or_else(|| FormatError::parse(path, k + 9, "expected 'ITEM: ATOMS ...'"))?;
        let columns: Vec<String> = header["ITEM: ATOMS".len()..]
            .split_whitespace()
            .map(String::from)
            .collect();
        let mut rows = Vec::with_capacity(n);
        for r in 0..n {
            let ln = k + 9 + r;
            let line = lines
                .get(ln)
                .ok_or_else(|| FormatError::parse(path, ln + 1, "frame ends early"))?;
            let row: Vec<f64> = line
                .split_whitespace()
                .map(|w| num(path, ln + 1, "dump value", Some(w)))
                .collect::<Result<_>>()?;
            if row.len() != columns.len() {
                return Err(FormatError::parse(
                    path,
                    ln + 1,
                    format!("expected {} values", columns.len()),
                ));
            }
            rows.push(row);
        }
        frames.push(DumpFrame {
            step,
            columns,
            rows,
        });
        k += 9 + n;
    }
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::tests::gz;

    const SAMPLE: &str = "title line\n\n2 atoms\n1 atom types\n\n-1.0 1.0 xlo xhi\n-1.0 1.0 ylo yhi\n-1 1 zlo zhi\n\nAtoms # sphere\n\n1 1 0.1 2.5 -0.1 0.0 0.0\n2 1 0.1 2.5 0.1 0.04 0.03\n\nVelocities\n\n1 5.0 0.5 0.0 10.0 -20.0 30.0\n2 -5.0 -0.5 0.2 -15.0 5.0 25.0\n";

    #[test]
    fn reads_atoms_and_velocities() {
        let d = LammpsData::parse(Path::new("t.data"), SAMPLE).unwrap();
        assert_eq!(d.atoms.len(), 2);
        assert_eq!(d.atoms[1].x, [0.1, 0.04, 0.03]);
        assert_eq!(d.atoms[1].omega, [-15.0, 5.0, 25.0]);
        assert_eq!(d.lo, [-1.0; 3]);
        let again = LammpsData::parse(Path::new("t.data"), &d.to_text()).unwrap();
        assert_eq!(again.atoms, d.atoms);
    }

    #[test]
    fn bad_field_names_file_and_line() {
        let bad = SAMPLE.replace("2 1 0.1 2.5 0.1 0.04 0.03", "2 1 0.1 2.5 0.1 zz 0.03");
        let e = LammpsData::parse(Path::new("t.data"), &bad)
            .unwrap_err()
            .to_string();
        assert_eq!(e, "t.data:13: y: cannot read 'zz' as a number");
        let bad = SAMPLE.replace("2 atoms", "3 atoms");
        let e = LammpsData::parse(Path::new("t.data"), &bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("header says 3 atoms"), "{e}");
    }

    #[test]
    fn long_lines_comments_and_duplicates() {
        // a line of more words than the parser keeps: counted in full
        let long = SAMPLE.replace(
            "2 1 0.1 2.5 0.1 0.04 0.03",
            "2 1 0.1 2.5 0.1 0.04 0.03 0 0 0 1 2 3 4 5",
        );
        let e = LammpsData::parse(Path::new("t.data"), &long)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("t.data:13: ") && e.contains("got 15 fields"),
            "{e}"
        );
        // comments end a line anywhere; tabs separate words
        let commented = SAMPLE.replace(
            "2 1 0.1 2.5 0.1 0.04 0.03",
            "2\t1 0.1 2.5 0.1 0.04 0.03 # 9 9 9",
        );
        let d = LammpsData::parse(Path::new("t.data"), &commented).unwrap();
        assert_eq!(d.atoms[1].x, [0.1, 0.04, 0.03]);
        let twice = SAMPLE.replace("2 1 0.1 2.5 0.1 0.04 0.03", "1 1 0.1 2.5 0.1 0.04 0.03");
        let e = LammpsData::parse(Path::new("t.data"), &twice)
            .unwrap_err()
            .to_string();
        assert_eq!(e, "t.data:13: atom id 1 appears twice");
        // many atoms: every velocity finds its atom through the id map
        let n = 5000u64;
        let mut text = format!(
            "t\n\n{n} atoms\n1 atom types\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\nAtoms\n\n"
        );
        for k in 0..n {
            let id = 7 * k + 3;
            text += &format!("{id} 1 0.1 2.5 0.5 0.5 0.5\n");
        }
        text += "\nVelocities\n\n";
        for k in (0..n).rev() {
            let id = 7 * k + 3;
            text += &format!("{id} {k} 0 0 0 0 {id}\n");
        }
        let d = LammpsData::parse(Path::new("t.data"), &text).unwrap();
        assert!(d
            .atoms
            .iter()
            .enumerate()
            .all(|(k, a)| a.v[0] == k as f64 && a.omega[2] == a.id as f64));
        // ids spaced by a power of two hash apart (the low bits of a product repeat)
        let buckets: std::collections::HashSet<u64> = (0..4096u64)
            .map(|k| std::hash::BuildHasher::hash_one(&IdHash, k << 20) & 4095)
            .collect();
        assert!(buckets.len() > 2000, "{} buckets of 4096", buckets.len());
    }

    /// A data file of `n` atoms with velocities (about 110 bytes an atom).
    fn big_data(n: u64) -> String {
        let mut text = format!(
            "t\n\n{n} atoms\n1 atom types\n0 1 xlo xhi\n0 1 ylo yhi\n0 1 zlo zhi\n\nAtoms # sphere\n\n"
        );
        for k in 0..n {
            let f = k as f64 / n as f64;
            text += &format!("{} 1 0.1 2.5 {f:?} {:?} 0.5 0 0 0\n", 3 * k + 1, 1.0 - f);
        }
        text += "\nVelocities\n\n";
        for k in 0..n {
            text += &format!("{} {k} -1.5 0 0 0 {:?}\n", 3 * k + 1, 0.1 * k as f64);
        }
        text
    }

    #[test]
    fn a_file_read_in_pieces_is_the_file_read_whole() {
        let name = Path::new("t.data.gz");
        // (several pieces of decompressed text)
        let text = big_data(12_000);
        assert!(text.len() > 4 * crate::io::PIECE, "{}", text.len());
        let whole = LammpsData::parse(name, &text).unwrap();
        assert_eq!(whole.atoms.len(), 12_000);
        assert_eq!(whole.atoms[11_999].omega[2], 0.1 * 11_999.0);
        for overlap in [false, true] {
            assert!(LammpsData::from_bytes(name, &gz(text.as_bytes()), overlap).unwrap() == whole);
            assert!(LammpsData::from_bytes(name, text.as_bytes(), overlap).unwrap() == whole);
        }
        // the same first error, with its line, at whatever piece it is met
        let err =
            |text: &[u8], overlap: bool| match LammpsData::from_bytes(name, &gz(text), overlap) {
                Ok(_) => "no error".to_string(),
                Err(e) => e.to_string(),
            };
        let late = text.replace("\n34999 1 0.1 2.5 ", "\n34999 1 0.1 2.5x ");
        let e = LammpsData::parse(name, &late).err().map(|e| e.to_string());
        let e = e.unwrap_or_default();
        assert_eq!(
            e,
            "t.data.gz:11677: density: cannot read '2.5x' as a number"
        );
        assert_eq!(err(late.as_bytes(), true), e);
        // a bad line early, and later bytes that are not UTF-8: the text's error first
        let early = late.replacen("2.5", "2.5y", 1);
        let mut bytes = early.clone().into_bytes();
        let at = bytes.len() - 10;
        bytes[at] = 0xff;
        let e = err(&bytes, false);
        assert!(
            e.contains("not UTF-8 text: invalid utf-8 sequence of 1 bytes from index"),
            "{e}"
        );
        assert_eq!(err(&bytes, true), e);
        // and a damaged gzip stream before both
        let mut cut = gz(&bytes);
        cut.truncate(cut.len() - 100);
        let cut_err = |overlap| {
            LammpsData::from_bytes(name, &cut, overlap)
                .err()
                .map(|e| e.to_string())
        };
        let e = cut_err(false).unwrap_or_default();
        assert_eq!(cut_err(true).unwrap_or_default(), e);
        assert!(!e.contains("UTF-8") && !e.contains("density"), "{e}");
        // velocities in the atoms' order but for two swapped lines: each finds its atom
        let mut lines: Vec<&str> = text.lines().collect();
        let first = lines
            .iter()
            .position(|l| l.starts_with("4 1 -1.5 "))
            .unwrap();
        lines.swap(first, first + 5);
        let swapped = lines.join("\n");
        assert_ne!(swapped, text);
        assert!(LammpsData::parse(name, &swapped).unwrap() == whole);
    }

    #[test]
    fn dump_round_trip() {
        let a = DumpAtom {
            id: 7,
            kind: 2,
            radius: 0.05,
            x: [0.1, 0.2, 1.0 / 3.0],
            v: [1.0, -2.0, 3.5],
            omega: [0.0; 3],
            f: [1e-300, 0.0, -4.0],
            tq: [0.0; 3],
        };
        let mut s = String::new();
        write_dump_frame(
            &mut s,
            10,
            [0.0; 3],
            [1.0; 3],
            ["pp", "pp", "ff"],
            std::slice::from_ref(&a),
        );
        let dir = std::env::temp_dir().join(format!("talus-dump-{}", std::process::id()));
        std::fs::write(&dir, &s).unwrap();
        let frames = read_dump(&dir).unwrap();
        std::fs::remove_file(&dir).unwrap();
        assert_eq!(frames[0].step, 10);
        let z = frames[0].column("z").unwrap();
        assert_eq!(frames[0].rows[0][z], 1.0 / 3.0);
        assert_eq!(frames[0].rows[0][frames[0].column("fx").unwrap()], 1e-300);
    }
}
