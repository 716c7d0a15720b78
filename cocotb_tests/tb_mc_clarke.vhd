-- tb_mc_clarke: file-streaming bench of mc_clarke against the Python model.
--
-- firmware_model/fpga/verify.py writes one row per clock (in_valid, the
-- input codes, the model's expected codes; format in tb_mc_stream_pkg.vhd);
-- this bench generates its own clock, applies the rows to the entity and
-- checks every output and its latency with the scoreboard.  cocotb only
-- raises start and waits for done (cocotb_tests/mc_stream.py).

library ieee;
use ieee.std_logic_1164.all;

library std;
use std.textio.all;

use work.mc_fix_pkg.all;
use work.mc_params_pkg.all;
use work.tb_mc_stream_pkg.all;

entity tb_mc_clarke is
  generic (
    vector_file_g : string  := "vectors.txt";
    latency_g     : natural := 2;    -- stated latency (the model's LATENCY)
    max_reports_g : natural := 10
  );
  port (
    start           : in  std_logic;
    done            : out std_logic;
    errors          : out std_logic_vector(31 downto 0);
    vectors_checked : out std_logic_vector(31 downto 0)
  );
end entity tb_mc_clarke;

architecture sim of tb_mc_clarke is
  constant n_in_c  : natural := 2;
  constant n_out_c : natural := 2;

  signal clk       : std_logic := '0';
  signal running   : boolean   := false;
  signal rst       : std_logic := '1';
  signal in_valid  : std_logic := '0';
  signal out_valid : std_logic;

  signal i_a     : std_logic_vector(mc_fix_width(mc_fmt_i_phase_c) - 1 downto 0) := (others => '0');
  signal i_b     : std_logic_vector(mc_fix_width(mc_fmt_i_phase_c) - 1 downto 0) := (others => '0');
  signal i_alpha : std_logic_vector(mc_fix_width(mc_fmt_i_alpha_beta_c) - 1 downto 0);
  signal i_beta  : std_logic_vector(mc_fix_width(mc_fmt_i_alpha_beta_c) - 1 downto 0);
begin

  clk <= not clk after 5 ns when running else '0';

  dut : entity work.mc_clarke
    port map (clk => clk, rst => rst, in_valid => in_valid, out_valid => out_valid,
              i_a => i_a,
              i_b => i_b,
              i_alpha => i_alpha,
              i_beta => i_beta);

  p_main : process
    file f             : text;
    variable status_v  : file_open_status;
    variable row_v     : int_vec_t(0 to n_in_c + n_out_c);
    variable sb_v      : tb_scoreboard_t;
    variable cycle_v   : natural := 0;
    variable ended_v   : boolean := false;
    variable total_v   : integer := -1;
    variable rows_v    : natural := 0;
    variable drain_v   : natural := 0;
  begin
    done <= '0';
    sb_v.init("tb_mc_clarke", latency_g, max_reports_g);
    wait until start = '1';
    file_open(status_v, f, vector_file_g, read_mode);
    assert status_v = open_ok report "tb_mc_clarke: cannot open " & vector_file_g severity failure;
    running <= true;
    for k in 1 to 3 loop
      wait until rising_edge(clk);
    end loop;
    rst <= '0';

    loop
      wait until rising_edge(clk);
      cycle_v := cycle_v + 1;
      -- outputs of the cycle that ends at this edge
      if out_valid = '1' then
        sb_v.check((tb_to_int(i_alpha, mc_fmt_i_alpha_beta_c), tb_to_int(i_beta, mc_fmt_i_alpha_beta_c)),
                   cycle_v);
      end if;
      -- inputs of the next cycle
      if not ended_v then
        tb_read_row(f, row_v, ended_v, total_v);
      end if;
      if ended_v then
        in_valid <= '0';
        drain_v := drain_v + 1;
        exit when drain_v > latency_g + 4;
      else
        in_valid <= '1' when row_v(0) = 1 else '0';
        i_a     <= tb_to_slv(row_v(1), mc_fmt_i_phase_c);
        i_b     <= tb_to_slv(row_v(2), mc_fmt_i_phase_c);
        if row_v(0) = 1 then
          rows_v := rows_v + 1;
          sb_v.push(row_v(1 + n_in_c to n_in_c + n_out_c), cycle_v);
        end if;
      end if;
    end loop;
    file_close(f);

    if total_v < 0 then
      sb_v.error("vector file has no end line (truncated?)");
    elsif total_v /= rows_v then
      sb_v.error("file says " & integer'image(total_v) & " vectors, bench read " & integer'image(rows_v));
    end if;
    if sb_v.pending /= 0 then
      sb_v.error(integer'image(sb_v.pending) & " inputs without an output");
    end if;
    report "tb_mc_clarke: " & integer'image(sb_v.checked) & " vectors checked, "
           & integer'image(sb_v.errors) & " mismatches" severity note;
    errors          <= tb_word32(sb_v.errors);
    vectors_checked <= tb_word32(sb_v.checked);
    done    <= '1';
    running <= false;
    wait;
  end process p_main;

end architecture sim;
