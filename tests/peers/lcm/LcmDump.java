// Decodes LCM messages with the classes lcm-gen --java generated (the jar
// from scripts/build-lcm-jar.sh) and prints every field as JSON.
//
//   java -cp moca_lcmtypes.jar:/usr/share/java/lcm.jar:. LcmDump TYPE
//     stdin: one hex-encoded message per line
//     stdout: one JSON object per line (fields by name, via reflection)
//   java ... LcmDump --fingerprint TYPE   prints LCM_FINGERPRINT (16 hex digits)
//   java ... LcmDump --listen URL CHANNEL TYPE COUNT
//     subscribes with lcm.jar's own LCM client (as lcm-spy does), prints
//     READY, then one JSON line per message received, and exits after COUNT
//     (status 2 if COUNT messages did not arrive within 30 s)
//
// TYPE is package.struct (drake.lcmt_panda_status). Doubles are printed as
// {"f64":"<16 hex digits of the IEEE bits>"} for a bit-exact comparison.
// lcm-gen 1.3.1's Java code maps string bytes to chars one to one
// (Latin-1), so strings are turned back into their bytes and read as UTF-8.

import java.io.BufferedReader;
import java.io.InputStreamReader;
import java.io.PrintStream;
import java.lang.reflect.Array;
import java.lang.reflect.Field;
import java.lang.reflect.Modifier;
import java.nio.charset.StandardCharsets;

public class LcmDump {
    static String f64(double x) {
        return String.format("{\"f64\":\"%016x\"}", Double.doubleToRawLongBits(x));
    }

    static String str(String s) {
        String u = new String(s.getBytes(StandardCharsets.ISO_8859_1), StandardCharsets.UTF_8);
        StringBuilder b = new StringBuilder("\"");
        for (int i = 0; i < u.length(); i++) {
            char c = u.charAt(i);
            if (c == '"' || c == '\\') b.append('\\').append(c);
            else if (c < 0x20) b.append(String.format("\\u%04x", (int) c));
            else b.append(c);
        }
        return b.append('"').toString();
    }

    static String value(Object v) {
        if (v instanceof Double) return f64((Double) v);
        if (v instanceof String) return str((String) v);
        if (v instanceof Boolean) return v.toString();
        if (v instanceof Number) return Long.toString(((Number) v).longValue());
        if (v != null && v.getClass().isArray()) {
            StringBuilder b = new StringBuilder("[");
            for (int i = 0; i < Array.getLength(v); i++) {
                if (i > 0) b.append(',');
                b.append(value(Array.get(v, i)));
            }
            return b.append(']').toString();
        }
        throw new IllegalArgumentException("unsupported field value " + v);
    }

    static String json(Class<?> cls, Object msg) throws Exception {
        StringBuilder b = new StringBuilder("{");
        boolean first = true;
        for (Field f : cls.getFields()) {
            if (Modifier.isStatic(f.getModifiers())) continue;
            if (!first) b.append(',');
            first = false;
            b.append(str(f.getName())).append(':').append(value(f.get(msg)));
        }
        return b.append('}').toString();
    }

    static byte[] unhex(String h) {
        byte[] out = new byte[h.length() / 2];
        for (int i = 0; i < out.length; i++)
            out[i] = (byte) Integer.parseInt(h.substring(2 * i, 2 * i + 2), 16);
        return out;
    }

    public static void main(String[] args) throws Exception {
        final PrintStream out = new PrintStream(System.out, true, "UTF-8");
        if (args[0].equals("--fingerprint")) {
            long fp = Class.forName(args[1]).getField("LCM_FINGERPRINT").getLong(null);
            out.println(String.format("%016x", fp));
            return;
        }
        if (args[0].equals("--listen")) {
            final Class<?> cls = Class.forName(args[3]);
            final int count = Integer.parseInt(args[4]);
            final java.util.concurrent.CountDownLatch left = new java.util.concurrent.CountDownLatch(count);
            lcm.lcm.LCM lcm = new lcm.lcm.LCM(args[1]);
            lcm.subscribe(args[2], new lcm.lcm.LCMSubscriber() {
                public synchronized void messageReceived(lcm.lcm.LCM l, String channel, lcm.lcm.LCMDataInputStream ins) {
                    if (left.getCount() == 0) return;
                    try {
                        Object msg = cls.getConstructor(java.io.DataInput.class).newInstance(ins);
                        out.println(json(cls, msg));
                    } catch (Exception e) {
                        out.println("{\"error\":" + str(e.toString()) + "}");
                    }
                    left.countDown();
                }
            });
            out.println("READY");
            // Fail rather than hang when messages are lost.
            boolean all = left.await(30, java.util.concurrent.TimeUnit.SECONDS);
            out.flush();
            System.exit(all ? 0 : 2);
        }
        Class<?> cls = Class.forName(args[0]);
        BufferedReader in = new BufferedReader(new InputStreamReader(System.in, StandardCharsets.US_ASCII));
        String line;
        while ((line = in.readLine()) != null) {
            if (line.isEmpty()) continue;
            Object msg = cls.getConstructor(byte[].class).newInstance((Object) unhex(line.trim()));
            out.println(json(cls, msg));
        }
    }
}
