//! A second chance for ASCII files the `dxf` reader rejects over details
//! plansight never uses: extended data (XDATA, group codes 1000–1071) that the
//! reader cannot parse, and LWPOLYLINE width/bulge codes written before the
//! first vertex (both occur in real drawings).

/// The repaired text, or `None` when there was nothing to repair.
pub(super) fn repair_ascii(bytes: &[u8]) -> Option<Vec<u8>> {
    let text = String::from_utf8_lossy(bytes);
    let mut lines = text.lines();
    let mut out = String::with_capacity(text.len());
    let mut changed = false;
    // In an LWPOLYLINE before its first vertex (10)?
    let mut lw_before_vertex = false;
    while let (Some(code_line), Some(value)) = (lines.next(), lines.next()) {
        let code: Option<i32> = code_line.trim().parse().ok();
        let drop = match code {
            Some(0) => {
                lw_before_vertex = value.trim() == "LWPOLYLINE";
                false
            }
            Some(10) => {
                lw_before_vertex = false;
                false
            }
            Some(1000..=1071) => true,
            Some(40 | 41 | 42 | 91) => lw_before_vertex,
            _ => false,
        };
        if drop {
            changed = true;
        } else {
            out.push_str(code_line);
            out.push('\n');
            out.push_str(value);
            out.push('\n');
        }
        if code == Some(0) && value.trim() == "EOF" {
            break;
        }
    }
    changed.then(|| out.into_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drops_xdata_and_early_widths_only() {
        let text = "0\nLWPOLYLINE\n40\n0.0\n10\n1.0\n40\n2.0\n1001\nAPP\n1070\n3\n0\nEOF\n";
        let fixed = String::from_utf8(repair_ascii(text.as_bytes()).unwrap()).unwrap();
        assert_eq!(fixed, "0\nLWPOLYLINE\n10\n1.0\n40\n2.0\n0\nEOF\n");
        assert!(repair_ascii(b"0\nLINE\n10\n1.0\n0\nEOF\n").is_none());
    }
}
