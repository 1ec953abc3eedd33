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

/// The text without header date variables (`$TD…`) and without the OBJECTS
/// section (which also holds dates, and nothing plansight uses), or `None` if
/// there was neither, or when a header date is corrupt (not a number of days
/// below 10⁷: that file stays an error in every time zone). The reader panics on any date under some time zones
/// (dxf-rs issue #93).
pub(super) fn strip_dates(bytes: &[u8]) -> Option<Vec<u8>> {
    let text = String::from_utf8_lossy(bytes);
    let mut lines = text.lines();
    let mut out = String::with_capacity(text.len());
    let (mut in_date, mut in_objects, mut changed) = (false, false, false);
    let mut prev_section = false;
    while let (Some(code_line), Some(value)) = (lines.next(), lines.next()) {
        let (code, v) = (code_line.trim(), value.trim());
        match code {
            "9" => in_date = v.starts_with("$TD"),
            "0" => {
                in_date = false;
                if in_objects && v == "ENDSEC" {
                    in_objects = false;
                    changed = true;
                    continue;
                }
            }
            "2" if prev_section && v == "OBJECTS" => {
                in_objects = true;
                out.truncate(out.len() - "0\nSECTION\n".len());
            }
            _ => {}
        }
        if in_date && code == "40" && !v.parse::<f64>().is_ok_and(|d| d.abs() < 1e7) {
            return None;
        }
        prev_section = code == "0" && v == "SECTION";
        if in_date || in_objects {
            changed = true;
            continue;
        }
        out.push_str(code);
        out.push('\n');
        out.push_str(value);
        out.push('\n');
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

    #[test]
    fn strips_dates_and_objects_only() {
        let text = "9\n$ACADVER\n1\nAC1015\n9\n$TDCREATE\n40\n2458000.5\n9\n$INSUNITS\n70\n4\n\
                    0\nENDSEC\n0\nSECTION\n2\nOBJECTS\n0\nDICTIONARY\n0\nENDSEC\n0\nEOF\n";
        let fixed = String::from_utf8(strip_dates(text.as_bytes()).unwrap()).unwrap();
        let want = "9\n$ACADVER\n1\nAC1015\n9\n$INSUNITS\n70\n4\n0\nENDSEC\n0\nEOF\n";
        assert_eq!(fixed, want);
        let corrupt = "9\n$TDCREATE\n40\n1e20\n0\nENDSEC\n0\nEOF\n";
        assert!(strip_dates(corrupt.as_bytes()).is_none());
    }
}
