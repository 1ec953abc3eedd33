//! A light pass over ASCII DXF code pairs, for what the `dxf` reader loses:
//! entity types it drops (HATCH, MULTILEADER, ...), the file's own handles of
//! block entities (the reader renumbers them) and whether an entity had a
//! handle at all (R12 files often have none; the reader invents them).

use std::collections::{BTreeMap, HashMap};

/// Sub-entities that belong to the entity before them, not counted on their own.
const SUB_ENTITIES: [&str; 3] = ["VERTEX", "SEQEND", "ATTRIB"];

/// One top-level entity as written in the file.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct RawEntity {
    /// Type name (group code 0).
    pub kind: String,
    /// Handle (group code 5), upper case; `None` when the file gives none.
    pub handle: Option<String>,
    /// In paper space (67/1).
    pub paper: bool,
    /// Layer (group code 8), as written; `None` when the file gives none.
    pub layer: Option<String>,
}

/// What the scan found.
#[derive(Debug, Default)]
pub(super) struct AsciiScan {
    pub has_entities: bool,
    pub has_eof: bool,
    /// ENTITIES section, in file order.
    pub entities: Vec<RawEntity>,
    /// Block name (upper case) → its entities, in file order.
    pub blocks: HashMap<String, Vec<RawEntity>>,
}

#[derive(PartialEq)]
enum Section {
    Entities,
    Blocks,
    Other,
}

impl AsciiScan {
    /// Modelspace entity counts by type.
    pub fn modelspace_counts(&self) -> BTreeMap<String, usize> {
        let mut counts = BTreeMap::new();
        for e in self.entities.iter().filter(|e| !e.paper) {
            *counts.entry(e.kind.clone()).or_default() += 1;
        }
        counts
    }
}

/// One pass over the code/value line pairs. Stops at `0/EOF`, like the reader.
pub(super) fn scan_ascii(bytes: &[u8]) -> AsciiScan {
    let text = String::from_utf8_lossy(bytes);
    let mut lines = text.lines().map(str::trim);
    let mut scan = AsciiScan::default();
    let mut section = Section::Other;
    let mut after_section = false;
    // Reading a BLOCK header (its name is the first code 2), and the open block.
    let (mut block_header, mut block): (bool, Option<String>) = (false, None);
    // The entity whose codes are being read, if it is a top-level one.
    let mut open = false;
    while let (Some(code), Some(value)) = (lines.next(), lines.next()) {
        let list = match (&section, &block) {
            (Section::Entities, _) => Some(&mut scan.entities),
            (Section::Blocks, Some(name)) => scan.blocks.get_mut(name),
            _ => None,
        };
        match code {
            "0" => {
                open = false;
                block_header = false;
                match value {
                    "EOF" => {
                        scan.has_eof = true;
                        break;
                    }
                    "SECTION" => after_section = true,
                    "ENDSEC" => section = Section::Other,
                    "BLOCK" if section == Section::Blocks => block_header = true,
                    "ENDBLK" if section == Section::Blocks => block = None,
                    name if !SUB_ENTITIES.contains(&name) => {
                        if let Some(list) = list {
                            list.push(RawEntity {
                                kind: name.to_string(),
                                handle: None,
                                paper: false,
                                layer: None,
                            });
                            open = true;
                        }
                    }
                    _ => {}
                }
            }
            "2" if after_section => {
                after_section = false;
                section = match value {
                    "ENTITIES" => {
                        scan.has_entities = true;
                        Section::Entities
                    }
                    "BLOCKS" => Section::Blocks,
                    _ => Section::Other,
                };
            }
            "2" if block_header => {
                block_header = false;
                let name = value.to_ascii_uppercase();
                scan.blocks.entry(name.clone()).or_default().clear();
                block = Some(name);
            }
            "5" if open => {
                if let Some(e) = list.and_then(|l| l.last_mut())
                    && e.handle.is_none()
                {
                    e.handle = Some(value.to_ascii_uppercase());
                }
            }
            "8" if open => {
                if let Some(e) = list.and_then(|l| l.last_mut())
                    && e.layer.is_none()
                {
                    e.layer = Some(value.to_string());
                }
            }
            "67" if open => {
                if let Some(e) = list.and_then(|l| l.last_mut()) {
                    e.paper = value == "1";
                }
            }
            _ => after_section = false,
        }
    }
    scan
}

/// The file's id for each entity the reader returned, matched by type in order
/// (the reader keeps file order but drops some types). `None` where the file
/// gives no handle or the entity could not be matched.
pub(super) fn align<'a>(
    raw: &[RawEntity],
    read_types: impl Iterator<Item = &'a str>,
) -> Vec<Option<String>> {
    let mut j = 0;
    read_types
        .map(|t| match raw[j..].iter().position(|r| r.kind == t) {
            Some(k) => {
                j += k + 1;
                raw[j - 1].handle.clone()
            }
            None => None,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_counts_modelspace_and_skips_sub_entities() {
        let text = "0\nSECTION\n2\nENTITIES\n0\nLINE\n8\n0\n0\nPOLYLINE\n5\nA1\n0\nVERTEX\n5\nA2\n\
                    0\nSEQEND\n0\nHATCH\n67\n1\n0\nHATCH\n0\nENDSEC\n0\nEOF\ntrash\n0\nLINE\n";
        let s = scan_ascii(text.as_bytes());
        assert!(s.has_entities && s.has_eof);
        let c = s.modelspace_counts();
        assert_eq!(c.get("LINE"), Some(&1));
        assert_eq!(c.get("HATCH"), Some(&1));
        assert!(!c.contains_key("VERTEX"));
        assert_eq!(s.entities[0].handle, None);
        assert_eq!(s.entities[1].handle.as_deref(), Some("A1"));
        assert_eq!(s.entities[0].layer.as_deref(), Some("0"));
        assert_eq!(s.entities[1].layer, None);
    }

    #[test]
    fn scan_keeps_block_entity_handles() {
        let text = "0\nSECTION\n2\nBLOCKS\n0\nBLOCK\n5\n20\n2\nDoor\n0\nLINE\n5\nb1\n0\nHATCH\n5\nB2\n\
                    0\nARC\n5\nB3\n0\nENDBLK\n0\nENDSEC\n0\nEOF\n";
        let s = scan_ascii(text.as_bytes());
        let door = &s.blocks["DOOR"];
        assert_eq!(door.len(), 3);
        // The reader dropped the HATCH: LINE and ARC still get their own handles.
        let ids = align(door, ["LINE", "ARC"].into_iter());
        assert_eq!(ids, vec![Some("B1".to_string()), Some("B3".to_string())]);
    }
}
