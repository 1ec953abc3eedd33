//! A fix-up of dxf 0.6.2's ASCII output for attributes.
//!
//! For R2007 and later, dxf 0.6.2 writes every ATTRIB/ATTDEF as a *multiline*
//! attribute (MText flag 2, its `Default`) followed by an embedded MTEXT with
//! handle 0. Its own reader then stops gathering an INSERT's attributes at that
//! MTEXT, so on reload the second and later ATTRIBs, the MTEXT and the SEQEND
//! leak into modelspace as loose entities. Plansight's attributes are single
//! line, so the embedded MTEXT is dropped and the flag set to 0 (single line),
//! which is what AutoCAD writes for a plain attribute.
//!
//! It also writes transparency `440 0` on every entity, which is not a valid
//! transparency value (ezdxf's audit flags each one); an absent 440 means
//! "by layer", so those pairs are dropped.

/// Rewrites the code pairs of an ASCII DXF (`code\r\nvalue\r\n` …): drops the
/// MTEXT that directly follows an ATTRIB or ATTDEF and zeroes that
/// attribute's MText flag (the first group 70 after its `AcDbXrecord` marker).
/// Drops `440 0` pairs. Anything that does not look like the dxf crate's
/// layout is left unchanged.
pub(super) fn single_line_attributes(ascii: &[u8]) -> Vec<u8> {
    let text = String::from_utf8_lossy(ascii);
    let lines: Vec<&str> = text.split("\r\n").collect();
    let mut out = String::with_capacity(text.len());
    // Type of the entity being written (value of the last group 0).
    let mut current = "";
    let mut skipping = false;
    // Inside an attribute, after `100 AcDbXrecord`, before its first 70.
    let mut flag_pending = false;
    let mut i = 0;
    while i + 1 < lines.len() {
        let (code, value) = (lines[i], lines[i + 1]);
        i += 2;
        let code_n = code.trim();
        if code_n == "0" {
            let follows_attribute = current == "ATTRIB" || current == "ATTDEF";
            skipping = value == "MTEXT" && follows_attribute;
            flag_pending = false;
            if !skipping {
                current = value;
            }
        }
        if skipping || (code_n == "440" && value.trim() == "0") {
            continue;
        }
        let is_attribute = current == "ATTRIB" || current == "ATTDEF";
        let mut value = value.to_string();
        if is_attribute && code_n == "100" && value == "AcDbXrecord" {
            flag_pending = true;
        } else if flag_pending && code_n == "70" {
            value = "     0".to_string();
            flag_pending = false;
        }
        out.push_str(code);
        out.push_str("\r\n");
        out.push_str(&value);
        out.push_str("\r\n");
    }
    // An odd trailing piece (normally the empty string after the last CRLF).
    if i < lines.len() && !lines[i].is_empty() {
        out.push_str(lines[i]);
    }
    out.into_bytes()
}

#[cfg(test)]
mod tests {
    use super::single_line_attributes;

    fn dxf(pairs: &[(&str, &str)]) -> String {
        pairs
            .iter()
            .map(|(c, v)| format!("{c}\r\n{v}\r\n"))
            .collect()
    }

    #[test]
    fn drops_mtext_after_attrib_and_clears_flag() {
        let input = dxf(&[
            ("  0", "INSERT"),
            ("  2", "B"),
            ("  0", "ATTRIB"),
            ("440", "        0"),
            ("100", "AcDbXrecord"),
            ("280", "     0"),
            (" 70", "     2"),
            (" 70", "     0"),
            ("  0", "MTEXT"),
            ("  5", "0"),
            ("  1", ""),
            ("  0", "SEQEND"),
            ("  0", "MTEXT"),
            ("  1", "kept: not after an attribute"),
        ]);
        let want = dxf(&[
            ("  0", "INSERT"),
            ("  2", "B"),
            ("  0", "ATTRIB"),
            ("100", "AcDbXrecord"),
            ("280", "     0"),
            (" 70", "     0"),
            (" 70", "     0"),
            ("  0", "SEQEND"),
            ("  0", "MTEXT"),
            ("  1", "kept: not after an attribute"),
        ]);
        let got = String::from_utf8(single_line_attributes(input.as_bytes())).unwrap();
        assert_eq!(got, want);
    }

    #[test]
    fn other_input_is_unchanged() {
        let input = dxf(&[
            ("  0", "LINE"),
            (" 70", "     2"),
            ("440", " 33554636"),
            ("  0", "EOF"),
        ]);
        let got = single_line_attributes(input.as_bytes());
        assert_eq!(got, input.as_bytes());
    }
}
