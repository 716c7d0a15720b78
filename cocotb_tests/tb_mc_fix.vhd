-- tb_mc_fix: file-streaming bench of mc_fix_pkg against the Python model.
--
-- Python (cocotb_tests/test_mc_fix.py) writes stimulus and the model's
-- expected results into a text file; this bench applies the selected
-- primitive to every vector and compares.  It never holds expected values
-- of its own.  Ports are flat (GHDL's VPI cannot show records to cocotb):
-- cocotb drives clk and start, then waits for done and reads errors and
-- vectors_checked.
--
-- Vector file (one record per line, fields separated by spaces):
--   # ...                              comment
--   C op rnd ovf as ai af bs bi bf rs ri rf n
--                                      configuration for the lines below:
--                                      op id (mc_fix_vectors.OPS), rounding and
--                                      overflow codes, formats of a, b and the
--                                      result, shift count n
--   AAAAAAAAAAAAAAAA BBBBBBBBBBBBBBBB EEEEEEEEEEEEEEEE
--                                      one vector: codes of a, b and of the
--                                      expected result, each as 16 hex digits
--                                      (64-bit two's complement); the low
--                                      width-of-format bits are the code
--   E count                            end: number of vectors in the file
-- A file without its end line (truncated) counts as one error.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

library std;
use std.textio.all;

use work.mc_fix_pkg.all;

entity tb_mc_fix is
  generic (
    vector_file_g     : string   := "mc_fix_vectors.txt";
    vectors_per_clk_g : positive := 256;   -- vectors checked per rising edge of clk
    max_reports_g     : natural  := 10     -- mismatches reported in detail
  );
  port (
    clk             : in  std_logic;
    start           : in  std_logic;
    done            : out std_logic;
    errors          : out std_logic_vector(31 downto 0);
    vectors_checked : out std_logic_vector(31 downto 0)
  );
end entity tb_mc_fix;

architecture rtl of tb_mc_fix is

  -- op ids shared with firmware_model/verify/mc_fix_vectors.py (OPS)
  constant op_resize_c   : natural := 0;
  constant op_round_c    : natural := 1;
  constant op_saturate_c : natural := 2;
  constant op_add_c      : natural := 3;
  constant op_sub_c      : natural := 4;
  constant op_mult_c     : natural := 5;
  constant op_neg_c      : natural := 6;
  constant op_abs_c      : natural := 7;
  constant op_shift_c    : natural := 8;

  subtype word64_t is std_logic_vector(63 downto 0);

  function apply(op : natural; a : word64_t; a_fmt : mc_fix_fmt_t; b : word64_t; b_fmt : mc_fix_fmt_t;
                 n : integer; r_fmt : mc_fix_fmt_t; rnd : mc_fix_rnd_t; ovf : mc_fix_ovf_t)
                 return std_logic_vector is
    constant aw_c : natural := mc_fix_width(a_fmt);
    constant bw_c : natural := mc_fix_width(b_fmt);
  begin
    case op is
      when op_resize_c   => return mc_fix_resize(a(aw_c - 1 downto 0), a_fmt, r_fmt, rnd, ovf);
      when op_round_c    => return mc_fix_round(a(aw_c - 1 downto 0), a_fmt, r_fmt, rnd);
      when op_saturate_c => return mc_fix_saturate(a(aw_c - 1 downto 0), a_fmt, r_fmt, ovf);
      when op_add_c      => return mc_fix_add(a(aw_c - 1 downto 0), a_fmt, b(bw_c - 1 downto 0), b_fmt, r_fmt, rnd, ovf);
      when op_sub_c      => return mc_fix_sub(a(aw_c - 1 downto 0), a_fmt, b(bw_c - 1 downto 0), b_fmt, r_fmt, rnd, ovf);
      when op_mult_c     => return mc_fix_mult(a(aw_c - 1 downto 0), a_fmt, b(bw_c - 1 downto 0), b_fmt, r_fmt, rnd, ovf);
      when op_neg_c      => return mc_fix_neg(a(aw_c - 1 downto 0), a_fmt, r_fmt, rnd, ovf);
      when op_abs_c      => return mc_fix_abs(a(aw_c - 1 downto 0), a_fmt, r_fmt, rnd, ovf);
      when op_shift_c    => return mc_fix_shift(a(aw_c - 1 downto 0), a_fmt, n, r_fmt, rnd, ovf);
      when others =>
        report "tb_mc_fix: unknown op id " & integer'image(op) severity failure;
        return "";
    end case;
  end function;

begin

  p_check : process
    file vec_f         : text;
    variable status_v  : file_open_status;
    variable l_v       : line;
    variable ch_v      : character;
    variable line_no_v : natural := 0;
    variable op_v      : natural := 0;
    variable code_v    : natural;
    variable rnd_v     : mc_fix_rnd_t := mc_fix_rnd_floor;
    variable ovf_v     : mc_fix_ovf_t := mc_fix_ovf_wrap;
    variable a_fmt_v   : mc_fix_fmt_t := (s => 1, i => 0, f => 0);
    variable b_fmt_v   : mc_fix_fmt_t := (s => 1, i => 0, f => 0);
    variable r_fmt_v   : mc_fix_fmt_t := (s => 1, i => 0, f => 0);
    variable n_v       : integer := 0;
    variable have_cfg_v : boolean := false;
    variable a_v, b_v, e_v : word64_t;
    variable rw_v      : natural;
    variable count_v   : natural := 0;
    variable errors_v  : natural := 0;
    variable in_clk_v  : natural := 0;
    variable ended_v   : boolean := false;
    variable total_v   : natural;

    procedure read_fmt(variable l : inout line; variable fmt : out mc_fix_fmt_t) is
      variable s_v, i_v, f_v : integer;
    begin
      read(l, s_v);
      read(l, i_v);
      read(l, f_v);
      fmt := (s => s_v, i => i_v, f => f_v);
    end procedure;

    procedure publish is
    begin
      errors          <= std_logic_vector(to_unsigned(errors_v, 32));
      vectors_checked <= std_logic_vector(to_unsigned(count_v, 32));
    end procedure;

  begin
    done <= '0';
    publish;
    wait until rising_edge(clk) and start = '1';

    file_open(status_v, vec_f, vector_file_g, read_mode);
    assert status_v = open_ok
      report "tb_mc_fix: cannot open vector file " & vector_file_g severity failure;

    while not endfile(vec_f) loop
      readline(vec_f, l_v);
      line_no_v := line_no_v + 1;
      if l_v'length = 0 then
        next;
      end if;
      ch_v := l_v(l_v'left);
      if ch_v = '#' then
        next;
      elsif ch_v = 'C' then
        read(l_v, ch_v);
        read(l_v, op_v);
        read(l_v, code_v);
        rnd_v := mc_fix_rnd_from_int(code_v);
        read(l_v, code_v);
        ovf_v := mc_fix_ovf_from_int(code_v);
        read_fmt(l_v, a_fmt_v);
        read_fmt(l_v, b_fmt_v);
        read_fmt(l_v, r_fmt_v);
        read(l_v, n_v);
        rw_v := mc_fix_width(r_fmt_v);
        have_cfg_v := true;
      elsif ch_v = 'E' then
        read(l_v, ch_v);
        read(l_v, total_v);
        ended_v := true;
        if total_v /= count_v then
          report "tb_mc_fix: file says " & integer'image(total_v) & " vectors, bench read "
                 & integer'image(count_v) severity error;
          errors_v := errors_v + 1;
        end if;
      else
        assert have_cfg_v
          report "tb_mc_fix: vector before any configuration line, line " & integer'image(line_no_v)
          severity failure;
        hread(l_v, a_v);
        hread(l_v, b_v);
        hread(l_v, e_v);
        count_v := count_v + 1;
        if apply(op_v, a_v, a_fmt_v, b_v, b_fmt_v, n_v, r_fmt_v, rnd_v, ovf_v) /= e_v(rw_v - 1 downto 0) then
          errors_v := errors_v + 1;
          if errors_v <= max_reports_g then
            report "tb_mc_fix: MISMATCH line " & integer'image(line_no_v)
                   & " op=" & integer'image(op_v)
                   & " rnd=" & integer'image(mc_fix_rnd_to_int(rnd_v))
                   & " ovf=" & integer'image(mc_fix_ovf_to_int(ovf_v))
                   & " a_fmt=" & mc_fix_fmt_image(a_fmt_v)
                   & " b_fmt=" & mc_fix_fmt_image(b_fmt_v)
                   & " r_fmt=" & mc_fix_fmt_image(r_fmt_v)
                   & " n=" & integer'image(n_v)
                   & " a=" & to_hstring(a_v) & " b=" & to_hstring(b_v)
                   & " expected=" & to_hstring(e_v(rw_v - 1 downto 0))
                   & " got=" & to_hstring(apply(op_v, a_v, a_fmt_v, b_v, b_fmt_v, n_v, r_fmt_v, rnd_v, ovf_v))
              severity error;
          end if;
        end if;
        in_clk_v := in_clk_v + 1;
        if in_clk_v = vectors_per_clk_g then
          in_clk_v := 0;
          publish;
          wait until rising_edge(clk);
        end if;
      end if;
    end loop;
    file_close(vec_f);

    if not ended_v then
      report "tb_mc_fix: vector file has no end line (truncated?)" severity error;
      errors_v := errors_v + 1;
    end if;
    report "tb_mc_fix: " & integer'image(count_v) & " vectors checked, "
           & integer'image(errors_v) & " mismatches" severity note;
    publish;
    done <= '1';
    wait;
  end process p_check;

end architecture rtl;
