//! Mesh files: glTF 2.0 (`.gltf`/`.glb`, the `gltf` crate; TEXCOORD_1 becomes the lightmap UV set),
//! Wavefront OBJ (`tobj`) and PLY, ASCII or binary, optionally gzipped (`ply-rs-bw`, `flate2`).
//!
//! Allocation limits: the file size is checked before reading (and the gzip stream is read with a
//! cap), PLY headers and glTF accessors are checked against [`crate::mesh::MAX_VERTICES`] /
//! [`crate::mesh::MAX_TRIANGLES`] before their elements are read. Every error names the file.

use crate::mesh::{Mesh, MeshError, MeshReport, MAX_TRIANGLES, MAX_VERTICES};
use glam::{Mat4, Vec2, Vec3};
use std::io::Read;
use std::path::{Path, PathBuf};

/// Largest mesh file accepted (compressed or not), and largest decompressed PLY.
pub const MAX_FILE_BYTES: u64 = 2 << 30;

/// A mesh file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum MeshFileError {
    /// The OS refused.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The file is not a mesh in a format we read, or is damaged.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The mesh in it is invalid.
    #[error("{path}: {source}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        source: MeshError,
    },
}

fn parse_err(path: &Path, m: impl std::fmt::Display) -> MeshFileError {
    MeshFileError::Parse {
        path: path.to_path_buf(),
        message: m.to_string(),
    }
}

/// Loads a mesh file (format from the extension: .obj, .ply, .ply.gz, .gltf, .glb).
pub fn load_mesh(path: &Path) -> Result<(Mesh, MeshReport), MeshFileError> {
    let io = |source| MeshFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let len = std::fs::metadata(path).map_err(io)?.len();
    if len > MAX_FILE_BYTES {
        return Err(parse_err(
            path,
            format!("file of {len} bytes exceeds the limit of {MAX_FILE_BYTES} bytes"),
        ));
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let raw = if name.ends_with(".obj") {
        read_obj(path)?
    } else if name.ends_with(".ply") || name.ends_with(".ply.gz") {
        let bytes = std::fs::read(path).map_err(io)?;
        return load_ply_bytes(path, &bytes);
    } else if name.ends_with(".gltf") || name.ends_with(".glb") {
        read_gltf(path)?
    } else {
        return Err(parse_err(
            path,
            "unknown mesh format (use .obj, .ply, .ply.gz, .gltf or .glb)",
        ));
    };
    validate(path, raw)
}

/// Loads a PLY (ASCII or binary, gzipped or not — told by the gzip magic) from memory; `path`
/// names it in messages.
pub fn load_ply_bytes(path: &Path, bytes: &[u8]) -> Result<(Mesh, MeshReport), MeshFileError> {
    let raw = if bytes.starts_with(&[0x1f, 0x8b]) {
        let mut plain = Vec::new();
        flate2::read::GzDecoder::new(bytes)
            .take(MAX_FILE_BYTES + 1)
            .read_to_end(&mut plain)
            .map_err(|e| parse_err(path, format!("bad gzip data: {e}")))?;
        if plain.len() as u64 > MAX_FILE_BYTES {
            return Err(parse_err(path, "decompresses to more than 2 GiB"));
        }
        read_ply(path, &plain)?
    } else {
        let name = path.to_string_lossy().to_ascii_lowercase();
        if name.ends_with(".gz") {
            return Err(parse_err(path, "bad gzip data: no gzip header"));
        }
        read_ply(path, bytes)?
    };
    validate(path, raw)
}

fn validate(path: &Path, raw: Raw) -> Result<(Mesh, MeshReport), MeshFileError> {
    Mesh::new(raw.positions, raw.normals, raw.uv2, raw.indices).map_err(|source| {
        MeshFileError::Invalid {
            path: path.to_path_buf(),
            source,
        }
    })
}

struct Raw {
    positions: Vec<Vec3>,
    normals: Option<Vec<Vec3>>,
    uv2: Option<Vec<Vec2>>,
    indices: Vec<[u64; 3]>,
}

const OBJ_OPTIONS: tobj::LoadOptions = tobj::LoadOptions {
    triangulate: true,
    single_index: true,
    ignore_points: true,
    ignore_lines: true,
};

fn read_obj(path: &Path) -> Result<Raw, MeshFileError> {
    let (models, _) = tobj::load_obj(path, &OBJ_OPTIONS).map_err(|e| parse_err(path, e))?;
    obj_raw(models)
}

/// Loads a Wavefront OBJ from memory (materials are not read); `path` names it in messages.
pub fn load_obj_bytes(path: &Path, bytes: &[u8]) -> Result<(Mesh, MeshReport), MeshFileError> {
    let mut reader = std::io::BufReader::new(bytes);
    let (models, _) = tobj::load_obj_buf(&mut reader, &OBJ_OPTIONS, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| parse_err(path, e))?;
    validate(path, obj_raw(models)?)
}

fn obj_raw(models: Vec<tobj::Model>) -> Result<Raw, MeshFileError> {
    let mut raw = Raw {
        positions: Vec::new(),
        normals: Some(Vec::new()),
        uv2: None,
        indices: Vec::new(),
    };
    for m in models {
        let m = m.mesh;
        let base = raw.positions.len() as u64;
        let nv = m.positions.len() / 3;
        raw.positions.extend(
            m.positions
                .chunks_exact(3)
                .map(|p| Vec3::new(p[0], p[1], p[2])),
        );
        match (&mut raw.normals, m.normals.len() == 3 * nv && nv > 0) {
            (Some(n), true) => n.extend(
                m.normals
                    .chunks_exact(3)
                    .map(|p| Vec3::new(p[0], p[1], p[2])),
            ),
            (n, _) => *n = None,
        }
        raw.indices.extend(
            m.indices
                .chunks_exact(3)
                .map(|t| [base + t[0] as u64, base + t[1] as u64, base + t[2] as u64]),
        );
    }
    Ok(raw)
}

fn read_ply(path: &Path, bytes: &[u8]) -> Result<Raw, MeshFileError> {
    use ply_rs_bw::parser::Parser;
    use ply_rs_bw::ply::{DefaultElement, Property};
    // Counts from the header first: refuse before ply-rs allocates per element.
    let head_len = bytes
        .windows(10)
        .position(|w| w == b"end_header")
        .ok_or_else(|| parse_err(path, "not a PLY file (no end_header)"))?;
    let head = String::from_utf8_lossy(&bytes[..head_len]);
    if !head.starts_with("ply") {
        return Err(parse_err(path, "not a PLY file (no 'ply' magic)"));
    }
    for line in head.lines() {
        let w: Vec<&str> = line.split_whitespace().collect();
        if w.len() == 3 && w[0] == "element" {
            let n: u64 = w[2]
                .parse()
                .map_err(|_| parse_err(path, format!("bad element count in '{line}'")))?;
            let limit = if w[1] == "face" {
                MAX_TRIANGLES
            } else {
                MAX_VERTICES
            } as u64;
            if n > limit {
                return Err(MeshFileError::Invalid {
                    path: path.to_path_buf(),
                    source: MeshError::TooLarge {
                        what: if w[1] == "face" {
                            "PLY faces"
                        } else {
                            "PLY vertices"
                        },
                        count: n,
                        limit,
                    },
                });
            }
        }
    }
    let parser = Parser::<DefaultElement>::new();
    let mut cur = std::io::Cursor::new(bytes);
    let ply = parser
        .read_ply(&mut cur)
        .map_err(|e| parse_err(path, format!("damaged PLY: {e}")))?;
    let num = |p: Option<&Property>| -> Option<f64> {
        Some(match p? {
            Property::Float(v) => *v as f64,
            Property::Double(v) => *v,
            Property::Int(v) => *v as f64,
            Property::UInt(v) => *v as f64,
            Property::Short(v) => *v as f64,
            Property::UShort(v) => *v as f64,
            Property::Char(v) => *v as f64,
            Property::UChar(v) => *v as f64,
            _ => return None,
        })
    };
    let verts = ply
        .payload
        .get("vertex")
        .ok_or_else(|| parse_err(path, "PLY has no vertex element"))?;
    let mut positions = Vec::with_capacity(verts.len());
    let mut normals = Vec::with_capacity(verts.len());
    let mut has_normals = true;
    for (i, v) in verts.iter().enumerate() {
        let c = |k: &str| num(v.get(k));
        let (Some(x), Some(y), Some(z)) = (c("x"), c("y"), c("z")) else {
            return Err(parse_err(path, format!("vertex {i} lacks numeric x, y, z")));
        };
        positions.push(Vec3::new(x as f32, y as f32, z as f32));
        match (c("nx"), c("ny"), c("nz")) {
            (Some(a), Some(b), Some(d)) => normals.push(Vec3::new(a as f32, b as f32, d as f32)),
            _ => has_normals = false,
        }
    }
    let faces = ply
        .payload
        .get("face")
        .ok_or_else(|| parse_err(path, "PLY has no face element"))?;
    let mut indices = Vec::with_capacity(faces.len());
    for (f, face) in faces.iter().enumerate() {
        let list: Vec<u64> = match face
            .get("vertex_indices")
            .or_else(|| face.get("vertex_index"))
        {
            Some(Property::ListInt(l)) => l.iter().map(|&i| i.max(-1) as i64 as u64).collect(),
            Some(Property::ListUInt(l)) => l.iter().map(|&i| i as u64).collect(),
            Some(Property::ListShort(l)) => l.iter().map(|&i| i.max(-1) as i64 as u64).collect(),
            Some(Property::ListUShort(l)) => l.iter().map(|&i| i as u64).collect(),
            Some(Property::ListUChar(l)) => l.iter().map(|&i| i as u64).collect(),
            Some(Property::ListChar(l)) => l.iter().map(|&i| i.max(-1) as i64 as u64).collect(),
            _ => {
                return Err(parse_err(
                    path,
                    format!("face {f} has no vertex_indices list"),
                ))
            }
        };
        if list.len() < 3 {
            return Err(parse_err(
                path,
                format!("face {f} has {} vertices", list.len()),
            ));
        }
        if indices.len() + list.len() - 2 > MAX_TRIANGLES {
            return Err(MeshFileError::Invalid {
                path: path.to_path_buf(),
                source: MeshError::TooLarge {
                    what: "triangles",
                    count: (indices.len() + list.len()) as u64,
                    limit: MAX_TRIANGLES as u64,
                },
            });
        }
        for k in 1..list.len() - 1 {
            indices.push([list[0], list[k], list[k + 1]]); // fan: PLY polygons are convex
        }
    }
    Ok(Raw {
        positions,
        normals: has_normals.then_some(normals),
        uv2: None,
        indices,
    })
}

/// Checks a GLB's header and chunk lengths against the data before the gltf crate sees them: its
/// reader computes `length - 12` in u32 (a header length of 7 asks for 4 GiB) and its slice
/// parser subtracts in usize (an overflow panic with overflow checks on).
fn check_glb(bytes: &[u8]) -> Result<&[u8], String> {
    let u32_at = |o: usize| -> Option<u32> {
        Some(u32::from_le_bytes(bytes.get(o..o + 4)?.try_into().ok()?))
    };
    let (Some(version), Some(total)) = (u32_at(4), u32_at(8)) else {
        return Err("GLB shorter than its 12-byte header".into());
    };
    if version != 2 {
        return Err(format!("GLB version {version} (only 2 is read)"));
    }
    let total = total as usize;
    if total < 20 || total > bytes.len() {
        return Err(format!(
            "GLB header says {total} bytes but the file has {} (at least 20 needed)",
            bytes.len()
        ));
    }
    let mut at = 12;
    while at < total {
        let (Some(len), Some(_ty)) = (u32_at(at), u32_at(at + 4)) else {
            return Err(format!("GLB chunk header at byte {at} is cut off"));
        };
        let end = at as u64 + 8 + len as u64;
        if end > total as u64 {
            return Err(format!(
                "GLB chunk at byte {at} of {len} bytes runs past the {total}-byte file"
            ));
        }
        at = end as usize;
    }
    Ok(&bytes[..total])
}

/// Checks the indices that gltf-json's own validation follows without a bounds check (a primitive's
/// POSITION accessor: `mesh.rs` indexes `root.accessors` directly and panics on a damaged file).
fn check_gltf_indices(root: &gltf::json::Root) -> Result<(), String> {
    let n = root.accessors.len();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            let bad = prim
                .attributes
                .values()
                .chain(prim.indices.as_ref())
                .map(|i| i.value())
                .find(|&i| i >= n);
            if let Some(i) = bad {
                return Err(format!(
                    "mesh {m} primitive {p} refers to accessor {i} but there are {n} accessors"
                ));
            }
        }
    }
    // The sparse index reader panics (`unreachable!`) on a component type other than u8/u16/u32.
    use gltf::json::accessor::ComponentType as C;
    use gltf::json::validation::Checked;
    for (a, acc) in root.accessors.iter().enumerate() {
        if let Some(sp) = &acc.sparse {
            let ok = matches!(
                sp.indices.component_type,
                Checked::Valid(gltf::json::accessor::IndexComponentType(
                    C::U8 | C::U16 | C::U32
                ))
            );
            if !ok {
                return Err(format!(
                    "accessor {a}: sparse indices must be unsigned integers"
                ));
            }
        }
    }
    Ok(())
}

/// Checks the component types of the accessors we read against the spec: the gltf crate's
/// readers hit `unreachable!()` on others (a `TEXCOORD_1` of u32, indices of f32: found by the
/// fuzz target), and its validation does not look at them.
fn check_gltf_types(doc: &gltf::Document) -> Result<(), String> {
    use gltf::accessor::{DataType as D, Dimensions};
    use gltf::Semantic;
    for mesh in doc.meshes() {
        for prim in mesh.primitives() {
            let at = || format!("mesh {} primitive {}", mesh.index(), prim.index());
            for (sem, acc) in prim.attributes() {
                let (dt, dim) = (acc.data_type(), acc.dimensions());
                let ok = match &sem {
                    Semantic::Positions | Semantic::Normals => {
                        dt == D::F32 && dim == Dimensions::Vec3
                    }
                    Semantic::TexCoords(_) => {
                        matches!(dt, D::F32 | D::U8 | D::U16) && dim == Dimensions::Vec2
                    }
                    _ => true, // not read
                };
                if !ok {
                    return Err(format!(
                        "{}: attribute {sem:?} (accessor {}) is {dt:?} {dim:?}, which glTF does not allow",
                        at(),
                        acc.index()
                    ));
                }
            }
            if let Some(acc) = prim.indices() {
                let ok = matches!(acc.data_type(), D::U8 | D::U16 | D::U32)
                    && acc.dimensions() == Dimensions::Scalar;
                if !ok {
                    return Err(format!(
                        "{}: indices (accessor {}) are {:?} {:?}, not unsigned integer scalars",
                        at(),
                        acc.index(),
                        acc.data_type(),
                        acc.dimensions()
                    ));
                }
            }
        }
    }
    Ok(())
}

fn read_gltf(path: &Path) -> Result<Raw, MeshFileError> {
    let bytes = std::fs::read(path).map_err(|source| MeshFileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    read_gltf_bytes(path, &bytes, Some(path.parent().unwrap_or(Path::new(""))))
}

/// Loads a `.gltf`/`.glb` from memory; `path` names it in messages. External buffers are read
/// relative to `base`; with `None` they are refused (data URIs and the GLB chunk still work).
pub fn load_gltf_bytes(
    path: &Path,
    bytes: &[u8],
    base: Option<&Path>,
) -> Result<(Mesh, MeshReport), MeshFileError> {
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(parse_err(path, "glTF larger than 2 GiB"));
    }
    validate(path, read_gltf_bytes(path, bytes, base)?)
}

fn read_gltf_bytes(path: &Path, bytes: &[u8], base: Option<&Path>) -> Result<Raw, MeshFileError> {
    let (doc, buffers) = gltf_from_bytes(path, bytes, base)?;
    let mut raw = Raw {
        positions: Vec::new(),
        normals: Some(Vec::new()),
        uv2: Some(Vec::new()),
        indices: Vec::new(),
    };
    let scene = doc
        .default_scene()
        .or_else(|| doc.scenes().next())
        .ok_or_else(|| parse_err(path, "glTF has no scene"))?;
    let mut stack: Vec<(gltf::Node, Mat4)> = scene.nodes().map(|n| (n, Mat4::IDENTITY)).collect();
    let mut depth_guard = 0usize;
    while let Some((node, parent)) = stack.pop() {
        depth_guard += 1;
        if depth_guard > 1_000_000 {
            return Err(parse_err(path, "glTF node hierarchy too large or cyclic"));
        }
        let m = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        for c in node.children() {
            stack.push((c, m));
        }
        let Some(mesh) = node.mesh() else { continue };
        let nm = Mat4::from_mat3(glam::Mat3::from_mat4(m).inverse().transpose());
        for prim in mesh.primitives() {
            if prim.mode() != gltf::mesh::Mode::Triangles {
                continue;
            }
            for (_, acc) in prim.attributes() {
                if acc.count() > MAX_VERTICES || raw.positions.len() + acc.count() > MAX_VERTICES {
                    return Err(MeshFileError::Invalid {
                        path: path.to_path_buf(),
                        source: MeshError::TooLarge {
                            what: "glTF vertices",
                            count: acc.count() as u64,
                            limit: MAX_VERTICES as u64,
                        },
                    });
                }
            }
            let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
            let pos: Vec<Vec3> = reader
                .read_positions()
                .ok_or_else(|| parse_err(path, "primitive without POSITION"))?
                .map(|p| m.transform_point3(Vec3::from(p)))
                .collect();
            let base = raw.positions.len() as u64;
            let nv = pos.len();
            match (&mut raw.normals, reader.read_normals()) {
                (Some(n), Some(it)) => {
                    let before = n.len();
                    n.extend(it.map(|v| nm.transform_vector3(Vec3::from(v))));
                    if n.len() - before != nv {
                        raw.normals = None;
                    }
                }
                (n, _) => *n = None,
            }
            match (&mut raw.uv2, reader.read_tex_coords(1)) {
                (Some(u), Some(it)) => {
                    let before = u.len();
                    u.extend(it.into_f32().map(Vec2::from));
                    if u.len() - before != nv {
                        raw.uv2 = None;
                    }
                }
                (u, _) => *u = None,
            }
            raw.positions.extend(pos);
            match reader.read_indices() {
                Some(ix) => {
                    let ix: Vec<u64> = ix.into_u32().map(|i| base + i as u64).collect();
                    if ix.len() / 3 + raw.indices.len() > MAX_TRIANGLES {
                        return Err(MeshFileError::Invalid {
                            path: path.to_path_buf(),
                            source: MeshError::TooLarge {
                                what: "glTF triangles",
                                count: (ix.len() / 3) as u64,
                                limit: MAX_TRIANGLES as u64,
                            },
                        });
                    }
                    raw.indices
                        .extend(ix.chunks_exact(3).map(|t| [t[0], t[1], t[2]]));
                }
                None => raw.indices.extend(
                    (0..nv as u64 / 3).map(|t| [base + 3 * t, base + 3 * t + 1, base + 3 * t + 2]),
                ),
            }
        }
    }
    if raw.positions.is_empty() {
        return Err(parse_err(path, "glTF scene has no triangle meshes"));
    }
    Ok(raw)
}

/// Parses and validates a `.gltf`/`.glb` held in memory and loads its buffers (external ones
/// relative to `path`'s folder); images are not loaded (meshes only need geometry).
fn gltf_from_bytes(
    path: &Path,
    bytes: &[u8],
    base: Option<&Path>,
) -> Result<(gltf::Document, Vec<gltf::buffer::Data>), MeshFileError> {
    let bytes = if bytes.starts_with(b"glTF") {
        check_glb(bytes).map_err(|m| parse_err(path, m))?
    } else {
        bytes
    };
    let unchecked =
        gltf::Gltf::from_slice_without_validation(bytes).map_err(|e| parse_err(path, e))?;
    let gltf::Gltf { document, blob } = unchecked;
    let json = document.into_json();
    check_gltf_indices(&json).map_err(|m| parse_err(path, m))?;
    let doc = gltf::Document::from_json(json).map_err(|e| parse_err(path, e))?;
    check_gltf_types(&doc).map_err(|m| parse_err(path, m))?;
    let buffers = gltf::import_buffers(&doc, base, blob).map_err(|e| parse_err(path, e))?;
    Ok((doc, buffers))
}
