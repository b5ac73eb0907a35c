//! ros2msg schema texts, in the concatenated form that MCAP's `ros2msg` schema
//! encoding, rosbag2, Foxglove and rerun read: the top-level `.msg` definition, then
//! each nested type once (depth first, in order of first use) after a line of 80 `=`
//! and a line `MSG: pkg/Name`.

/// One `.msg` definition and the message types its fields use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MsgDef {
    /// Full ROS 2 type name, `pkg/msg/Name`.
    pub name: &'static str,
    /// The `.msg` text of this type alone (fields refer to other types as `pkg/Name`).
    pub text: &'static str,
    /// The message types referenced by this type's fields, in order of first use.
    pub deps: &'static [MsgDef],
}

/// The separator line before each nested definition.
pub const SEPARATOR: &str = "================================================================================";

impl MsgDef {
    /// `pkg/Name` (the form used in `MSG:` lines and field types) of `pkg/msg/Name`.
    pub fn short_name(&self) -> String {
        short_name(self.name)
    }

    /// The full schema text: this definition, then every nested one.
    pub fn schema_text(&self) -> String {
        let mut out = String::with_capacity(512);
        push_text(&mut out, self.text);
        let mut seen: Vec<&'static str> = vec![self.name];
        self.push_deps(&mut out, &mut seen);
        out
    }

    fn push_deps(&self, out: &mut String, seen: &mut Vec<&'static str>) {
        for dep in self.deps {
            if seen.contains(&dep.name) {
                continue;
            }
            seen.push(dep.name);
            out.push_str(SEPARATOR);
            out.push('\n');
            out.push_str("MSG: ");
            out.push_str(&dep.short_name());
            out.push('\n');
            push_text(out, dep.text);
            dep.push_deps(out, seen);
        }
    }
}

/// `pkg/msg/Name` -> `pkg/Name`; other names unchanged.
pub fn short_name(name: &str) -> String {
    match name.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => name.to_owned(),
    }
}

/// Appends `text` with exactly one trailing newline.
fn push_text(out: &mut String, text: &str) {
    out.push_str(text.trim_end_matches('\n'));
    out.push('\n');
}

#[cfg(test)]
mod tests {
    use super::*;

    const LEAF: MsgDef = MsgDef { name: "a/msg/Leaf", text: "int32 x\n", deps: &[] };
    const MID: MsgDef = MsgDef { name: "b/msg/Mid", text: "a/Leaf l\n", deps: &[LEAF] };
    const TOP: MsgDef = MsgDef { name: "c/msg/Top", text: "b/Mid m\na/Leaf l", deps: &[MID, LEAF] };

    #[test]
    fn nested_types_follow_depth_first_once_each() {
        let sep = "=".repeat(80);
        assert_eq!(
            TOP.schema_text(),
            format!("b/Mid m\na/Leaf l\n{sep}\nMSG: b/Mid\na/Leaf l\n{sep}\nMSG: a/Leaf\nint32 x\n")
        );
        assert_eq!(SEPARATOR.len(), 80);
    }

    #[test]
    fn short_names_drop_the_msg_part() {
        assert_eq!(short_name("std_msgs/msg/Header"), "std_msgs/Header");
        assert_eq!(short_name("Header"), "Header");
    }
}
