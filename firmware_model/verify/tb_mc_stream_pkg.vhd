-- tb_mc_stream_pkg: what the file-streaming benches of the FPGA blocks share:
-- the vector-file reader and the scoreboard, used by the streaming bench
-- entity tb_mc_stream (tb_mc_stream.vhd beside this file).  Simulation only.
--
-- Vector file, written by firmware_model/verify/stream.py from the Python
-- model (the benches never hold expected values of their own):
--   # ...                     comment
--   v x1 .. xn e1 .. em       one clock cycle: in_valid (0/1), the input
--                             codes and the model's output codes for them
--                             (decimal integers, the codes of the formats;
--                             for v = 0 the inputs are arbitrary and the
--                             expected codes 0, unused)
--   W n                       n clock cycles with in_valid = '0', inputs held
--                             (the gaps a block with II > 1 needs, without
--                             a row per clock)
--   R n                       n clock cycles with rst = '1', in_valid = '0':
--                             a stateful block starts a new sequence (the
--                             writer drains first: nothing may be in flight)
--   E count                   end: number of rows with v = 1
-- A bench applies one row per clock, pushes the expected codes of valid rows
-- into a scoreboard and pops one entry for every cycle with out_valid = '1',
-- checking the codes and that the output came exactly latency_g cycles after
-- its input.  Outputs without an input, inputs without an output (also at a
-- reset), a count that disagrees with the end line and a file without end
-- line are errors.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

library std;
use std.textio.all;

use work.mc_fix_pkg.all;

package tb_mc_stream_pkg is

  constant tb_max_cols_c  : natural := 8;    -- outputs per row, at most
  constant tb_fifo_len_c  : natural := 64;   -- vectors in flight, at most

  type int_vec_t is array (natural range <>) of integer;

  -- code (an integer) <-> std_logic_vector of fmt (at most 32 bits signed,
  -- 31 unsigned).  Bit loops on integers: numeric_std's to_signed /
  -- to_integer copy and metavalue-check the vector on every call, which was
  -- ~13 % of a Clarke simulation (perf).  A vector holding anything but
  -- '0'/'1' converts to tb_meta_c, a code no output reaches (outputs are at
  -- most 31 bits), so an 'X'/'U' output is a mismatch, never a silent 0.
  constant tb_meta_c : integer := integer'low;
  function tb_to_slv(x : integer; fmt : mc_fix_fmt_t) return std_logic_vector;
  function tb_to_int(x : std_logic_vector; fmt : mc_fix_fmt_t) return integer;
  function tb_to_int(x : std_logic) return integer;   -- '0' -> 0, '1' -> 1, else tb_meta_c
  function tb_to_uint(x : std_logic_vector) return integer;   -- unsigned, at most 31 bits (a lane)
  function tb_word32(n : natural) return std_logic_vector;  -- for the counter ports

  -- Next line of the file that is not a comment: kind is 'v' (a data row,
  -- read into row: v'length integers), 'W' or 'R' (n = its count), 'E' (the
  -- end line, n = its count) or 'X' (end of file without an end line).
  procedure tb_read_line(file f : text; variable kind : out character; variable row : out int_vec_t;
                         variable n : out integer);

  function tb_image(v : int_vec_t) return string;

  type tb_scoreboard_t is protected
    procedure init(name : string; latency : natural; max_reports : natural);
    -- expected codes of an input applied in clock cycle `cycle`
    procedure push(expected : int_vec_t; cycle : natural);
    -- codes presented with out_valid = '1', sampled at cycle `cycle`
    procedure check(got : int_vec_t; cycle : natural);
    procedure error(msg : string);
    impure function pending return natural;
    impure function errors return natural;
    impure function checked return natural;
  end protected tb_scoreboard_t;

end package tb_mc_stream_pkg;

package body tb_mc_stream_pkg is

  function tb_to_slv(x : integer; fmt : mc_fix_fmt_t) return std_logic_vector is
    constant w_c : natural := mc_fix_width(fmt);
    variable r_v : std_logic_vector(w_c - 1 downto 0);
    variable v_v : integer := x;
  begin
    -- two's complement, low bit first (mod 2 is 0 or 1, the halving exact)
    for k in 0 to w_c - 1 loop
      if v_v mod 2 = 1 then
        r_v(k) := '1';
        v_v := (v_v - 1) / 2;
      else
        r_v(k) := '0';
        v_v := v_v / 2;
      end if;
    end loop;
    return r_v;
  end function;

  function tb_to_int(x : std_logic_vector; fmt : mc_fix_fmt_t) return integer is
    alias x_a : std_logic_vector(x'length - 1 downto 0) is x;
    variable r_v : integer := 0;
  begin
    for k in x_a'high downto 0 loop
      if x_a(k) = '1' then
        if k = x_a'high and fmt.s = 1 then
          r_v := -1;     -- the sign bit: -2**(w-1) built up without overflow
        else
          r_v := 2 * r_v + 1;
        end if;
      elsif x_a(k) = '0' then
        r_v := 2 * r_v;
      else
        return tb_meta_c;
      end if;
    end loop;
    return r_v;
  end function;

  function tb_to_uint(x : std_logic_vector) return integer is
  begin
    return tb_to_int(x, (s => 0, i => x'length, f => 0));
  end function;

  function tb_to_int(x : std_logic) return integer is
  begin
    if x = '1' then
      return 1;
    elsif x = '0' then
      return 0;
    end if;
    return tb_meta_c;
  end function;

  function tb_word32(n : natural) return std_logic_vector is
  begin
    return std_logic_vector(to_unsigned(n, 32));
  end function;

  procedure tb_read_line(file f : text; variable kind : out character; variable row : out int_vec_t;
                         variable n : out integer) is
    variable l_v  : line;
    variable ch_v : character;
    variable n_v  : integer;
  begin
    kind := 'X';
    n := -1;
    while not endfile(f) loop
      readline(f, l_v);
      if l_v'length = 0 or l_v(l_v'left) = '#' then
        deallocate(l_v);
        next;
      end if;
      ch_v := l_v(l_v'left);
      if ch_v = 'E' or ch_v = 'W' or ch_v = 'R' then
        read(l_v, ch_v);
        read(l_v, n_v);
        kind := ch_v;
        n := n_v;
      else
        for k in row'range loop
          read(l_v, n_v);
          row(k) := n_v;
        end loop;
        kind := 'v';
      end if;
      deallocate(l_v);
      return;
    end loop;
  end procedure;

  function tb_image(v : int_vec_t) return string is
  begin
    if v'length = 0 then
      return "";
    elsif v'length = 1 then
      return integer'image(v(v'low));
    end if;
    return integer'image(v(v'low)) & " " & tb_image(v(v'low + 1 to v'high));
  end function;

  type tb_scoreboard_t is protected body
    type store_t is array (0 to tb_fifo_len_c - 1) of int_vec_t(0 to tb_max_cols_c - 1);
    type cycles_t is array (0 to tb_fifo_len_c - 1) of natural;
    variable store_v   : store_t;
    variable cycle_v   : cycles_t;
    variable head_v    : natural := 0;   -- next to pop
    variable count_v   : natural := 0;   -- in flight
    variable errors_v  : natural := 0;
    variable checked_v : natural := 0;
    variable latency_v : natural := 1;
    variable reports_v : natural := 10;
    variable name_v    : line;

    procedure init(name : string; latency : natural; max_reports : natural) is
    begin
      name_v    := new string'(name);
      latency_v := latency;
      reports_v := max_reports;
    end procedure;

    procedure error(msg : string) is
    begin
      errors_v := errors_v + 1;
      if errors_v <= reports_v then
        report name_v.all & ": " & msg severity error;
      end if;
    end procedure;

    procedure push(expected : int_vec_t; cycle : natural) is
      variable k_v : natural;
    begin
      assert count_v < tb_fifo_len_c and expected'length <= tb_max_cols_c
        report name_v.all & ": scoreboard overflow (latency > fifo?)" severity failure;
      k_v := (head_v + count_v) mod tb_fifo_len_c;
      store_v(k_v) := (others => 0);
      store_v(k_v)(0 to expected'length - 1) := expected;
      cycle_v(k_v) := cycle;
      count_v := count_v + 1;
    end procedure;

    procedure check(got : int_vec_t; cycle : natural) is
      variable exp_v : int_vec_t(0 to got'length - 1);
      variable lat_v : integer;
    begin
      if count_v = 0 then
        error("out_valid at cycle " & integer'image(cycle) & " without an input: " & tb_image(got));
        return;
      end if;
      exp_v := store_v(head_v)(0 to got'length - 1);
      -- the row was applied after edge `cycle_v`, sampled at the next edge;
      -- the output cycle is read at edge `cycle`: latency = difference - 1
      lat_v := cycle - cycle_v(head_v) - 1;
      head_v := (head_v + 1) mod tb_fifo_len_c;
      count_v := count_v - 1;
      checked_v := checked_v + 1;
      if lat_v /= latency_v then
        error("MISMATCH latency " & integer'image(lat_v) & " cycles, stated " & integer'image(latency_v)
              & " (vector " & integer'image(checked_v) & ")");
      elsif got /= exp_v then
        error("MISMATCH vector " & integer'image(checked_v) & ": expected " & tb_image(exp_v)
              & " got " & tb_image(got));
      end if;
    end procedure;

    impure function pending return natural is
    begin
      return count_v;
    end function;

    impure function errors return natural is
    begin
      return errors_v;
    end function;

    impure function checked return natural is
    begin
      return checked_v;
    end function;
  end protected body tb_scoreboard_t;

end package body tb_mc_stream_pkg;
