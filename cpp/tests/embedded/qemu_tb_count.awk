# Instructions executed inside pinnpid_measured_step, from qemu-aarch64 -d in_asm,exec,nochain:
# in_asm lists each translation block (TB) once, with its instructions; exec logs each TB as it
# runs ("Trace ... [cs_base/pc/...] symbol"). The count is the sum of the sizes of the TBs run
# from the first TB of pinnpid_measured_step to its last one (its return), so every call it makes
# is included. Checked against qemu -singlestep (one instruction per TB): the same count.
function strip(h) { sub(/^0x/, "", h); sub(/^0+/, "", h); return h }
/^IN:/ { collecting = 1; n = 0; pc = ""; next }
collecting && /^0x[0-9a-f]+:/ { if (n == 0) pc = strip(substr($1, 1, length($1) - 1)); n++; next }
collecting && /^$/ { if (pc != "") size[pc] = n; collecting = 0; next }
/^Trace/ {
  split($4, parts, "/"); p = strip(parts[2]); c = size[p]
  if ($NF == "pinnpid_measured_step") { if (!started) { started = 1; start = total } ; total += c; end = total; next }
  total += c
}
END { print (started ? end - start : 0) }
