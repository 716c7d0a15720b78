-- mc_current_loop: the FPGA's work of one current-loop period, from the
-- sensor codes to the PWM compares (the top of the current-loop pipeline).
--
-- Bit-true twin of firmware_model/fpga/mc_current_loop.py (class
-- mc_current_loop): the composition of the block entities, with no
-- arithmetic of its own but the conversion of the DSP's current references
-- (mc_fmt_iq_ref_c, 32 bits on the DSP bus) to mc_fmt_i_dq_c, HALF_UP, SAT.
-- The benches prove the two equal (cocotb_tests/test_mc_current_loop.py).
--
--   angle path:    enc_count -> u_enc (mc_encoder) -> u_sincos (mc_sincos)
--   current path:  adc_a, adc_b -> u_adc (mc_adc_scale) -> u_clarke (mc_clarke)
--   then           u_rot (mc_park_ipark: Park) -> u_pi (mc_current_pi) -> u_rot
--                  (inverse Park, the angle of Park, held) -> u_svpwm (mc_svpwm)
--
-- Multipliers (the EP2C20 has 26 18x18 blocks for three axes): Park and
-- inverse Park share one rotator (four products), the PI forms its eight
-- products on one multiplier over eight clocks (mc_current_pi), and the
-- axes share the whole chain (axes_g below);
-- bench/bench_fpga_resources.py counts them.
--
-- Park's operands: each path's result is caught in holding registers when
-- its out_valid strobes, and Park starts in the cycle the later of the two
-- arrives (the earlier one from its registers, the later one straight from
-- the block): the shorter path is padded by exactly the difference, and by
-- nothing when the two latencies are equal (as for the shipped spec).  The
-- sin/cos registers also hold the angle for the inverse Park of the same
-- period.
--
-- Timing (the contract of firmware_model/fpga/_block.py, II = LATENCY):
-- one period in flight; in_valid is ignored while busy.  All outputs change
-- together, in the cycle out_valid = '1', mc_current_loop_latency_c clocks
-- after the accepted in_valid (= max(encoder + sincos, adc_scale + clarke)
-- + park + current PI + inverse Park + svpwm, the model's LATENCY):
-- cmp_a/b/c are mc_svpwm's output registers, the other outputs registers of
-- this entity loaded at the same clock edge.  A simulation assertion checks
-- that mc_svpwm's out_valid agrees with the package constant.  Outputs hold
-- while out_valid = '0'.  rst (synchronous) clears the state (the encoder's
-- history and position, the PI integrators) and anything in flight.
--
-- Axes (generic axes_g): one chain time-shared by axes_g drive axes.  The
-- axis code is sampled with in_valid (a period of an axis >= axes_g is not
-- accepted) and returned with the results on out_axis; the encoder and the
-- PI keep one state bank per axis, so the axes' periods may come in any
-- order (one period in flight: axes_g periods take axes_g * latency clocks
-- of the 5000-clock PWM period).  With axes_g = 1 the axis port may be left
-- open (axis 0).
--
-- State for a lock-step comparison (cocotb_tests/mc_current_loop_io.py
-- read_state, by hierarchy; flat banks, axis a at slice a): u_enc.hist_r
-- (the W counts of each axis), u_enc.primed_r, u_enc.position_r,
-- u_pi.s_d_r, u_pi.s_q_r.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

library work;
use work.mc_fix_pkg.all;
use work.mc_params_pkg.all;
use work.mc_axes_pkg.all;

entity mc_current_loop is
  generic (
    axes_g : positive := 1   -- axes time-sharing the chain
  );
  port (
    clk        : in  std_logic;
    rst        : in  std_logic;   -- synchronous, active high
    in_valid   : in  std_logic;
    axis       : in  std_logic_vector(mc_axis_width(axes_g) - 1 downto 0) := (others => '0');
    adc_a      : in  std_logic_vector(mc_fix_width(mc_fmt_adc_code_c) - 1 downto 0);
    adc_b      : in  std_logic_vector(mc_fix_width(mc_fmt_adc_code_c) - 1 downto 0);
    enc_count  : in  std_logic_vector(mc_fix_width(mc_fmt_theta_mech_c) - 1 downto 0);
    i_d_ref    : in  std_logic_vector(mc_fix_width(mc_fmt_iq_ref_c) - 1 downto 0);
    i_q_ref    : in  std_logic_vector(mc_fix_width(mc_fmt_iq_ref_c) - 1 downto 0);
    out_valid  : out std_logic;
    out_axis   : out std_logic_vector(mc_axis_width(axes_g) - 1 downto 0);
    cmp_a      : out std_logic_vector(mc_fix_width(mc_fmt_pwm_compare_c) - 1 downto 0);
    cmp_b      : out std_logic_vector(mc_fix_width(mc_fmt_pwm_compare_c) - 1 downto 0);
    cmp_c      : out std_logic_vector(mc_fix_width(mc_fmt_pwm_compare_c) - 1 downto 0);
    i_d        : out std_logic_vector(mc_fix_width(mc_fmt_i_dq_c) - 1 downto 0);
    i_q        : out std_logic_vector(mc_fix_width(mc_fmt_i_dq_c) - 1 downto 0);
    v_d        : out std_logic_vector(mc_fix_width(mc_fmt_v_dq_c) - 1 downto 0);
    v_q        : out std_logic_vector(mc_fix_width(mc_fmt_v_dq_c) - 1 downto 0);
    theta_elec : out std_logic_vector(mc_fix_width(mc_fmt_theta_elec_c) - 1 downto 0);
    omega      : out std_logic_vector(mc_fix_width(mc_fmt_omega_c) - 1 downto 0);
    position   : out std_logic_vector(mc_fix_width(mc_fmt_position_c) - 1 downto 0)
  );
end entity mc_current_loop;

architecture rtl of mc_current_loop is
  constant latency_c : positive := mc_current_loop_latency_c;

  subtype i_word_t   is std_logic_vector(mc_fix_width(mc_fmt_i_dq_c) - 1 downto 0);
  subtype ab_word_t  is std_logic_vector(mc_fix_width(mc_fmt_i_alpha_beta_c) - 1 downto 0);
  subtype ph_word_t  is std_logic_vector(mc_fix_width(mc_fmt_i_phase_c) - 1 downto 0);
  subtype sc_word_t  is std_logic_vector(mc_fix_width(mc_fmt_sin_cos_c) - 1 downto 0);
  subtype v_word_t   is std_logic_vector(mc_fix_width(mc_fmt_v_dq_c) - 1 downto 0);
  subtype vab_word_t is std_logic_vector(mc_fix_width(mc_fmt_v_alpha_beta_c) - 1 downto 0);
  subtype th_word_t  is std_logic_vector(mc_fix_width(mc_fmt_theta_elec_c) - 1 downto 0);
  subtype w_word_t   is std_logic_vector(mc_fix_width(mc_fmt_omega_c) - 1 downto 0);
  subtype pos_word_t is std_logic_vector(mc_fix_width(mc_fmt_position_c) - 1 downto 0);

  -- control
  signal cnt_r    : natural range 0 to latency_c - 1 := 0;   -- 0: idle, else cycles since the input
  signal accept   : std_logic;
  signal valid_r  : std_logic := '0';
  signal ref_d_r, ref_q_r : i_word_t := (others => '0');
  subtype ax_word_t  is std_logic_vector(mc_axis_width(axes_g) - 1 downto 0);
  signal ax_r, ax_out_r   : ax_word_t := (others => '0');   -- the axis in flight, of the outputs

  -- block outputs
  signal enc_valid, sc_valid, adc_valid, cl_valid, pk_valid, pi_valid, ip_valid, sv_valid : std_logic;
  signal enc_theta        : th_word_t;
  signal enc_omega        : w_word_t;
  signal enc_position     : pos_word_t;
  signal sc_sin, sc_cos   : sc_word_t;
  signal adc_i_a, adc_i_b : ph_word_t;
  signal cl_alpha, cl_beta : ab_word_t;
  signal pk_d, pk_q       : i_word_t;
  signal pi_d, pi_q       : v_word_t;
  signal ip_alpha, ip_beta : vab_word_t;

  -- the join before Park, the angle held for inverse Park
  signal sin_r, cos_r     : sc_word_t := (others => '0');
  signal alpha_r, beta_r  : ab_word_t := (others => '0');
  signal have_sc_r, have_cl_r : std_logic := '0';
  signal park_go          : std_logic;
  signal pk_sin, pk_cos   : sc_word_t;
  signal pk_alpha, pk_beta : ab_word_t;
  signal rot_go           : std_logic;
  signal rot_sin, rot_cos : sc_word_t;

  -- output registers (cmp_a/b/c: mc_svpwm's)
  signal id_r, iq_r       : i_word_t := (others => '0');
  signal vd_r, vq_r       : v_word_t := (others => '0');
  signal th_r             : th_word_t := (others => '0');
  signal w_r              : w_word_t := (others => '0');
  signal pos_r            : pos_word_t := (others => '0');
begin

  accept <= in_valid when cnt_r = 0 and unsigned(axis) < axes_g else '0';

  -- angle path
  u_enc : entity work.mc_encoder
    generic map (axes_g => axes_g)
    port map (clk => clk, rst => rst, in_valid => accept, axis => axis, enc_count => enc_count,
              out_valid => enc_valid, theta_elec => enc_theta, omega => enc_omega, position => enc_position);

  u_sincos : entity work.mc_sincos
    port map (clk => clk, rst => rst, in_valid => enc_valid, theta_elec => enc_theta,
              out_valid => sc_valid, sin => sc_sin, cos => sc_cos);

  -- current path
  u_adc : entity work.mc_adc_scale
    port map (clk => clk, rst => rst, in_valid => accept, adc_a => adc_a, adc_b => adc_b,
              out_valid => adc_valid, i_a => adc_i_a, i_b => adc_i_b);

  u_clarke : entity work.mc_clarke
    port map (clk => clk, rst => rst, in_valid => adc_valid, i_a => adc_i_a, i_b => adc_i_b,
              out_valid => cl_valid, i_alpha => cl_alpha, i_beta => cl_beta);

  -- the join: Park starts when both paths have delivered
  park_go  <= (sc_valid or have_sc_r) and (cl_valid or have_cl_r);
  pk_sin   <= sc_sin   when sc_valid = '1' else sin_r;
  pk_cos   <= sc_cos   when sc_valid = '1' else cos_r;
  pk_alpha <= cl_alpha when cl_valid = '1' else alpha_r;
  pk_beta  <= cl_beta  when cl_valid = '1' else beta_r;

  -- Park and inverse Park on one rotator (mc_park_ipark): Park at the join,
  -- inverse Park on the PI's result, never in the same clock
  rot_go  <= park_go or pi_valid;
  rot_sin <= sin_r when pi_valid = '1' else pk_sin;
  rot_cos <= cos_r when pi_valid = '1' else pk_cos;

  u_rot : entity work.mc_park_ipark
    port map (clk => clk, rst => rst, in_valid => rot_go, inverse => pi_valid,
              i_alpha => pk_alpha, i_beta => pk_beta, v_d => pi_d, v_q => pi_q, sin => rot_sin, cos => rot_cos,
              out_valid_p => pk_valid, i_d => pk_d, i_q => pk_q,
              out_valid_i => ip_valid, v_alpha => ip_alpha, v_beta => ip_beta);

  u_pi : entity work.mc_current_pi
    generic map (axes_g => axes_g)
    port map (clk => clk, rst => rst, in_valid => pk_valid, axis => ax_r, i_d_ref => ref_d_r, i_q_ref => ref_q_r,
              i_d => pk_d, i_q => pk_q, out_valid => pi_valid, v_d => pi_d, v_q => pi_q);

  u_svpwm : entity work.mc_svpwm
    port map (clk => clk, rst => rst, in_valid => ip_valid, v_alpha => ip_alpha, v_beta => ip_beta,
              out_valid => sv_valid, cmp_a => cmp_a, cmp_b => cmp_b, cmp_c => cmp_c);

  p_reg : process (clk)
  begin
    if rising_edge(clk) then
      -- the references of the accepted period
      if accept = '1' then
        ax_r    <= axis;
        ref_d_r <= mc_fix_resize(i_d_ref, mc_fmt_iq_ref_c, mc_fmt_i_dq_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
        ref_q_r <= mc_fix_resize(i_q_ref, mc_fmt_iq_ref_c, mc_fmt_i_dq_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
      end if;
      -- holding registers of the join
      if sc_valid = '1' then
        sin_r <= sc_sin;
        cos_r <= sc_cos;
      end if;
      if cl_valid = '1' then
        alpha_r <= cl_alpha;
        beta_r  <= cl_beta;
      end if;
      have_sc_r <= (have_sc_r or sc_valid) and not park_go;
      have_cl_r <= (have_cl_r or cl_valid) and not park_go;
      -- the period in flight; the outputs in cycle latency_c
      valid_r <= '0';
      if cnt_r = 0 then
        if accept = '1' then
          cnt_r <= 1;
        end if;
      elsif cnt_r = latency_c - 1 then
        cnt_r   <= 0;
        valid_r <= '1';
        ax_out_r <= ax_r;
        id_r    <= pk_d;
        iq_r    <= pk_q;
        vd_r    <= pi_d;
        vq_r    <= pi_q;
        th_r    <= enc_theta;
        w_r     <= enc_omega;
        pos_r   <= enc_position;
      else
        cnt_r <= cnt_r + 1;
      end if;
      if rst = '1' then
        cnt_r     <= 0;
        valid_r   <= '0';
        have_sc_r <= '0';
        have_cl_r <= '0';
      end if;
      assert rst = '1' or not (park_go = '1' and pi_valid = '1')
        report "mc_current_loop: Park and inverse Park in the same clock" severity error;
      -- simulation check of the stated latency against the blocks' own
      assert rst = '1' or sv_valid = valid_r
        report "mc_current_loop: mc_svpwm out_valid disagrees with mc_current_loop_latency_c = "
               & integer'image(latency_c) & " (regenerate mc_params_pkg: hilkit gen)" severity error;
    end if;
  end process p_reg;

  out_valid  <= valid_r;
  out_axis   <= ax_out_r;
  i_d        <= id_r;
  i_q        <= iq_r;
  v_d        <= vd_r;
  v_q        <= vq_r;
  theta_elec <= th_r;
  omega      <= w_r;
  position   <= pos_r;

end architecture rtl;
